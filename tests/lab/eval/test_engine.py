"""``fleet eval --engine``: the kinematic engine's report is the one it always was, and a
pybullet run gives the same report with the engine, its physical contacts and world/contacts."""

from __future__ import annotations

import json
from pathlib import Path

import msgspec
import pytest

from fleet.config.loader import load_scenario
from lab.cli import cli
from lab.eval.evaluate import evaluate
from tests import rrd

SCENARIOS = Path(__file__).resolve().parents[3] / "deploy" / "scenarios"


def test_the_kinematic_engine_is_the_default_and_has_no_physical_contacts() -> None:
    s = load_scenario(SCENARIOS / "paper-test5.toml", ["duration=4"])
    default, named = evaluate(s).report, evaluate(s, engine="kinematic").report
    assert msgspec.json.encode(default) == msgspec.json.encode(named)
    assert (default.engine, default.physical_contacts) == ("kinematic", None)
    with pytest.raises(ValueError, match="engine"):
        evaluate(s, engine="ode")  # type: ignore[arg-type]


def test_a_short_pybullet_eval_reports_its_engine_and_contacts(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pytest.importorskip("pybullet")
    path = str(SCENARIOS / "paper-test5.toml")
    args = ["eval", path, "--filter", "on", "--set", "duration=4", "--engine", "both"]
    assert cli([*args, "--out", str(tmp_path / "t5")]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].split()[-2:] == ["engine", "phys"]
    rows = [line.split() for line in lines[1:]]
    assert [r[-2] for r in rows] == ["kinematic", "pybullet"]
    kin = json.loads((tmp_path / "t5" / "report.json").read_text())
    phys = json.loads((tmp_path / "t5-pybullet" / "report.json").read_text())
    assert (kin["engine"], kin["physical_contacts"]) == ("kinematic", None)
    assert phys["engine"] == "pybullet"
    assert phys["physical_contacts"] == 0 == phys["physical_scene_contacts"]
    assert (rows[0][-1], rows[1][-1]) == ("-", "0")
    assert phys["steps"] == kin["steps"] == 200
    # the same agents on bodies that accelerate: close to the exact unicycles, not equal
    assert phys["e_g"] != kin["e_g"]
    assert phys["e_g"] == pytest.approx(kin["e_g"], rel=0.2)
    assert "world/contacts" in rrd.entity_paths(tmp_path / "t5-pybullet" / "run.rrd")
    assert "world/contacts" not in rrd.entity_paths(tmp_path / "t5" / "run.rrd")


def test_the_papers_law_on_robots_that_start_among_the_targets_makes_engine_contacts() -> None:
    pytest.importorskip("pybullet")
    # start-among without the filter: robots cross the group and touch targets (docs/safety.md)
    name = str(SCENARIOS / "start-among.toml")
    off = load_scenario(name, ["duration=15", "safety.enabled=false"])
    kin, phys = evaluate(off).report, evaluate(off, engine="pybullet").report
    assert kin.target_contacts > 0  # the geometric count of the kinematic world
    assert (phys.physical_contacts or 0) > 0
    on = load_scenario(name, ["duration=15", "safety.enabled=true"])
    assert evaluate(on, engine="pybullet").report.physical_contacts == 0  # the filter holds
