"""The csv source (the registry's one-file vendor): a recorded mocap stream read through a rig,
checked and bridged like a live system, and read by ``fleet check-rig``."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import zenoh

from fleet.node.zsession import child_args
from fleet.wire import keys
from fleet.wire.messages import Frame
from lab.bench.qtm_emulator import GuidedMotion
from lab.cli import cli as fleet_cli
from mocap_bridge import registry
from mocap_bridge.csv_source import CsvSource, read_stream, speed_of
from mocap_bridge.process import cli as bridge_cli
from mocap_bridge.source import SourceError
from tests.conftest import Recorder, Spawn, wait_until

RIG = """name = "csv-lab"
rate = 100.0
{source}
[transform]
units = "mm"
offset = [1.0, 0.0]
[[bodies]]
name = "tb3_1"
id = "r1"
[[bodies]]
name = "helmet_a"
id = "t1"
kind = "target"
"""
HEADER = "t,body,x,y,z,qx,qy,qz,qw"
Q90 = f"0,0,{math.sin(math.pi / 4)},{math.cos(math.pi / 4)}"  # 90 deg about z
STREAM = f"""{HEADER}
0.0,tb3_1,1000,2000,0,{Q90}
0.0,helmet_a,0,0,0,0,0,0,1
0.0,hat_b,5,5,5,0,0,0,1
0.01,tb3_1,1010,2000,0,{Q90}
0.01,helmet_a,oops,0,0,0,0,0,1
0.02,tb3_1,1020,2000
"""


def _rig(tmp_path: Path, source: str = "") -> Path:
    path = tmp_path / "rig.toml"
    path.write_text(RIG.format(source=source))
    return path


def _stream(tmp_path: Path, text: str = STREAM) -> Path:
    path = tmp_path / "stream.csv"
    path.write_text(text)
    return path


def test_the_rows_of_one_t_are_one_frame_of_the_rigs_bodies(tmp_path: Path) -> None:
    rig = registry.load_rig(_rig(tmp_path))
    frames: list[Frame] = []
    with CsvSource(_stream(tmp_path), rig, speed=10.0) as source:
        source.start(frames.append)
        wait_until(lambda: source.finished, 5.0, "the last frame")
    assert source.dropped == 2  # helmet_a's "oops", tb3_1's short row
    assert [(f.seq, f.stamp) for f in frames] == [(0, 0.0), (1, 0.01)]
    r1, t1 = frames[0].bodies
    assert (r1.id, r1.kind, t1.id, t1.kind) == ("r1", "robot", "t1", "target")  # hat_b ignored
    assert (r1.x, r1.y, r1.yaw) == pytest.approx((2.0, 2.0, math.pi / 2))  # mm, offset 1 m
    assert (t1.x, t1.y, t1.valid) == (1.0, 0.0, True)
    assert frames[1].bodies[0].x == pytest.approx(2.01)
    assert not frames[1].bodies[1].valid  # no readable row for helmet_a at t = 0.01


def test_a_bad_stream_or_option_is_one_line(tmp_path: Path) -> None:
    with pytest.raises(SourceError, match=r"^--source csv: .*nope\.csv: no such file$"):
        read_stream(tmp_path / "nope.csv")
    with pytest.raises(SourceError, match=r"stream\.csv: the header must be t,body,x,y,z,qx"):
        read_stream(_stream(tmp_path, "stamp,id,kind,x,y,yaw\n"))
    with pytest.raises(SourceError, match=r"^csv: unknown --mocap-option hostname"):
        speed_of({"hostname": "x"})
    for bad in ("0", "-1", "nan", "fast"):
        with pytest.raises(SourceError, match=f"^csv: speed='{bad}', expected a number > 0$"):
            speed_of({"speed": bad})
    assert speed_of({"speed": "2.5"}) == 2.5


def test_the_bridge_checks_a_csv_source_before_its_session(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rig, stream = str(_rig(tmp_path)), str(_stream(tmp_path))
    assert bridge_cli(["--source", "csv", stream, "--rig", rig, "--dry-run"]) == 0
    out = "".join(capsys.readouterr())
    assert f"csv {stream} (2 frames), 2 bodies of rig csv-lab at 100 Hz" in out, out
    assert bridge_cli(["--source", "csv", stream, "--dry-run"]) == 2
    assert "--source csv needs a FILE (t,body,x,y,z,qx,qy,qz,qw rows) and --rig FILE" in "".join(
        capsys.readouterr()
    )
    argv = ["--source", "csv", stream, "--rig", rig, "--mocap-option", "speed=0", "--dry-run"]
    assert bridge_cli(argv) == 2
    assert "csv: speed='0', expected a number > 0" in "".join(capsys.readouterr())


def test_the_bridge_streams_a_rigs_csv_source_and_exits_after_it(
    spawn: Spawn, router: str, bus: zenoh.Session, fleet_name: str, tmp_path: Path
) -> None:
    rows = [HEADER] + [f"{k / 100},tb3_1,{1000 + k},2000,0,0,0,0,1" for k in range(50)]
    stream = _stream(tmp_path, "\n".join(rows) + "\n")
    rig = _rig(
        tmp_path, f'[source]\nkind = "csv"\naddress = "{stream}"\noptions = {{ speed = "2" }}'
    )
    with Recorder(bus, keys.frame(fleet_name)) as mocap:
        bridge = spawn(["-m", "mocap_bridge", "--rig", str(rig), *child_args(router, fleet_name)])
        assert bridge.wait(30.0) == 0, bridge.output()
    frames = mocap.decoded(Frame)
    assert [f.seq for f in frames] == list(range(50))
    assert [b.valid for b in frames[-1].bodies] == [True, False]  # helmet_a has no rows
    assert frames[-1].bodies[0].x == pytest.approx(1.0 + 1.049)
    assert "forwarded 50 frames" in bridge.output()


def _guided_stream(tmp_path: Path, rate: float = 100.0) -> Path:
    """What ``fleet check-rig`` asks for, recorded: rest, push +x, push +y, turn ccw, rest."""
    motion = GuidedMotion(move=0.5, rest=0.8)
    rows = [HEADER]
    for k in range(int(motion.duration * rate) + 1):
        p = motion.pose(k / rate)
        q = f"0,0,{math.sin(p.yaw / 2)},{math.cos(p.yaw / 2)}"
        rows.append(f"{k / rate},tb3_1,{p.x},{p.y},{p.z},{q}")
    return _stream(tmp_path, "\n".join(rows) + "\n")


@pytest.mark.parametrize(
    ("transform", "last"),
    [
        ("", "ok: the rig agrees with the lab"),
        ('x_axis = "y"\ny_axis = "-x"', "fix: x_axis looks swapped or rotated: the body moved"),
    ],
)
def test_check_rig_reads_a_csv_rig_source(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], transform: str, last: str
) -> None:
    stream = _guided_stream(tmp_path)
    source = f'[source]\nkind = "csv"\naddress = "{stream}"\noptions = {{ speed = "4" }}'
    rig = _rig(tmp_path, source).read_text().replace("[transform]", f"[transform]\n{transform}")
    path = tmp_path / "rig.toml"
    path.write_text(rig)
    argv = ["check-rig", str(path), "--no-prompt", "--timeout", "10", "--settle", "0.3"]
    code = fleet_cli(argv)
    out = capsys.readouterr().out.splitlines()
    assert code == (0 if last.startswith("ok") else 1), out
    assert out[-1].startswith(last), out
