"""mocap_bridge.registry: the vendors found in the package, and what reads them (the rig file's
``[source] kind``, the bridge's --source choices and help, the extras)."""

from __future__ import annotations

import importlib.metadata
import re
import sys
from pathlib import Path

import pytest

from fleet.config.loader import ConfigError
from mocap_bridge import registry
from mocap_bridge.process import build_parser
from mocap_bridge.source import SourceError, SourceOptions

if sys.version_info >= (3, 11):
    import tomllib
else:  # Python 3.10: the same parser, as a package
    import tomli as tomllib

ROOT = Path(__file__).parents[2]
DEPLOY = ROOT / "deploy" / "rigs"


def _rig(tmp_path: Path, head: str) -> Path:
    path = tmp_path / "rig.toml"
    path.write_text(
        f'name = "t"\nrate = 100.0\n{head}\n[transform]\n\n[[bodies]]\nname = "a"\nid = "r1"\n'
    )
    return path


def test_every_source_module_is_a_vendor_in_rank_order() -> None:
    modules = sorted(p.stem for p in (ROOT / "mocap_bridge").glob("*_source.py"))
    found = registry.vendors()
    assert sorted(f"{kind}_source" for kind in found) == modules
    # the vendors of today, in this order (a new one may come anywhere: no edit here)
    known = ["sim", "replay", "qualisys", "motioncapture", "csv"]
    assert [kind for kind in found if kind in known] == known
    assert [kind for kind in registry.rig_kinds() if kind in known] == known[2:]
    assert all(found[kind].rig_field is None for kind in ("sim", "replay"))


def _distributions(extras: dict[str, list[str]], extra: str) -> set[str]:
    """The distributions an extra installs, the extras it includes resolved."""
    names: set[str] = set()
    for requirement in extras[extra]:
        inner = re.fullmatch(r"encirclement-fleet\[(.*)\]", requirement)
        if inner is not None:
            for each in inner.group(1).split(","):
                names |= _distributions(extras, each.strip())
        else:
            name = re.match(r"[A-Za-z0-9][A-Za-z0-9._-]*", requirement)
            assert name is not None, requirement
            names.add(re.sub(r"[-_.]+", "-", name.group(0)).lower())
    return names


def test_each_vendors_libraries_come_with_the_extra_it_names() -> None:
    """What ``--source KIND needs the [EXTRA] extra`` says is true of pyproject.toml."""
    extras = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"][
        "optional-dependencies"
    ]
    installed = importlib.metadata.packages_distributions()
    checked = 0
    for vendor in registry.vendors().values():
        assert (vendor.extra is None) == (not vendor.libraries), vendor.kind
        if vendor.extra is None:
            continue
        assert vendor.extra in extras, vendor.kind
        for library in vendor.libraries:
            dists = {re.sub(r"[-_.]+", "-", d).lower() for d in installed.get(library, [])}
            assert dists, f"{library} is not installed here"
            assert dists <= _distributions(extras, vendor.extra), (vendor.kind, library)
            checked += 1
    assert checked >= 4  # rerun, pyarrow (replay); qtm_rt (qualisys); motioncapture


@pytest.mark.parametrize(
    ("head", "message"),
    [
        ('[source]\nkind = "qualisys"', "kind 'qualisys' needs an address"),
        ('[source]\nkind = "motioncapture"', "kind 'motioncapture' needs a type"),
        ('[source]\nkind = "vicon"', "source.kind: expected one of 'qualisys', "),
        ('[source]\nkind = "sim"', "source.kind: expected one of 'qualisys', "),
        ('[source]\nkind = "csv"\ntype = "x.csv"', "kind 'csv' needs an address (the CSV"),
    ],
)
def test_a_bad_rig_source_is_one_line_naming_the_problem(
    tmp_path: Path, head: str, message: str
) -> None:
    with pytest.raises(ConfigError) as err:
        registry.load_rig(_rig(tmp_path, head))
    text = str(err.value)
    assert "\n" not in text
    assert text.startswith(str(tmp_path / "rig.toml"))
    assert message in text


def test_a_rig_sources_problem_names_its_table_once(tmp_path: Path) -> None:
    rig = (DEPLOY / "qualisys-lab.toml").read_text()
    path = tmp_path / "rig.toml"
    path.write_text(rig.replace('address = "192.168.1.20"\n', "", 1))
    with pytest.raises(ConfigError) as info:
        registry.load_rig(path)
    assert (
        str(info.value) == f"{path}: source: kind 'qualisys' needs an address (HOST[:PORT] of QTM)"
    )


def test_an_unknown_rig_kind_lists_the_rig_vendors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError) as info:
        registry.load_rig(_rig(tmp_path, '[source]\nkind = "vicon"'))
    kinds = ", ".join(map(repr, registry.rig_kinds()))
    assert (
        str(info.value)
        == f"{tmp_path / 'rig.toml'}: source.kind: expected one of {kinds}, got 'vicon'"
    )
    assert kinds.startswith("'qualisys', 'motioncapture', 'csv'")


def test_the_shipped_rig_names_its_qualisys_source() -> None:
    source = registry.load_rig(DEPLOY / "qualisys-lab.toml").source
    assert source is not None
    assert (source.kind, registry.rig_arg(source)) == ("qualisys", "192.168.1.20")


def test_a_rig_source_s_argument_is_its_vendors_field(tmp_path: Path) -> None:
    both = '[source]\nkind = "motioncapture"\ntype = "mock"\naddress = "qtm"'
    source = registry.load_rig(_rig(tmp_path, both)).source
    assert source is not None
    assert registry.rig_arg(source) == "mock"
    qualisys = both.replace("motioncapture", "qualisys")
    source = registry.load_rig(_rig(tmp_path, qualisys)).source
    assert source is not None
    assert registry.rig_arg(source) == "qtm"


def test_the_bridge_help_and_errors_list_every_vendor() -> None:
    usages = registry.usages()
    assert usages.startswith("sim, replay FILE, qualisys HOST[:PORT], motioncapture TYPE")
    assert usages.endswith(f" or {list(registry.vendors().values())[-1].usage}")
    source = next(a for a in build_parser()._actions if "--source" in a.option_strings)
    assert source.help == registry.source_help()
    for vendor in registry.vendors().values():
        assert f"{vendor.usage} ({vendor.help})" in registry.source_help()
    assert "qualisys HOST[:PORT] (QTM's real-time server through qtm-rt, port 22223" in (
        registry.source_help()
    )
    option = next(a for a in build_parser()._actions if "--mocap-option" in a.option_strings)
    assert option.help is not None
    assert "e.g. hostname=192.168.1.5" in option.help
    assert "frames=allframes (default), frequency:N or frequencydivisor:N" in option.help


def test_an_unknown_kind_is_a_one_line_source_error() -> None:
    with pytest.raises(SourceError, match=r"^--source: expected sim, replay FILE, .* got vicon$"):
        registry.check("vicon", SourceOptions())
    with pytest.raises(ValueError, match="unknown source 'vicon', expected one of sim, replay"):
        registry.open_source("vicon", None, "f", SourceOptions(), "--source vicon")


def test_a_missing_library_is_the_extras_one_line(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "qtm_rt", None)  # import qtm_rt: ModuleNotFoundError
    vendor = registry.vendor("qualisys")
    assert vendor is not None
    with pytest.raises(SourceError) as info:
        vendor.load("--source qualisys")
    assert str(info.value) == (
        "--source qualisys needs the [mocap] extra (no module 'qtm_rt' here): "
        "pip install 'encirclement-fleet[mocap]' (docs/install.md)"
    )
