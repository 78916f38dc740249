"""The CLI as a user meets it: help, version, info commands, and bad input (one line, exit 1)."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from vprtool import __version__
from vprtool.cli import main
from vprtool.core.types import LaserScan, Odometry
from vprtool.io.bags import BagWriter


def run(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    code = main(args)
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def assert_one_line_error(code: int, err: str, needle: str) -> None:
    assert code == 1, err
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, err
    assert lines[0].startswith("error: ")
    assert needle.lower() in lines[0].lower()
    assert "Traceback" not in err


def _small_bag(path: Path, fmt: str) -> Path:
    with BagWriter(path, fmt) as w:
        for i in range(11):
            t = 1_000_000_000 + i * 100_000_000
            w.write_odometry("/odom", Odometry(t, "odom", "base_link", 0.1 * i, 0.0, 0.0))
            if i % 2 == 0:
                w.write_scan(
                    "/scan",
                    LaserScan(t, "laser", -np.pi, np.pi / 180, 0.15, 12.0, np.full(360, 2.0, np.float32)),
                )
    return path


def test_help_lists_every_command(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(["--help"], capsys)
    assert code == 0
    for cmd in ("build-db", "relocalize", "evaluate", "sim", "detect", "demo", "bag", "map", "db"):
        assert f"  {cmd} " in out or f"  {cmd}\n" in out, cmd
    assert "Examples:" in out and "vprtool relocalize" in out


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(["--version"], capsys)
    assert code == 0 and out.strip() == f"vprtool {__version__}"


def test_usage_error_exits_2(capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run(["map", "info"], capsys)
    assert code == 2 and "Missing argument" in err
    code, _, err = run(["no-such-command"], capsys)
    assert code == 2


@pytest.mark.parametrize("fmt", ["mcap", "sqlite3", "ros1"])
def test_bag_info(tmp_path: Path, fmt: str, capsys: pytest.CaptureFixture[str]) -> None:
    bag = _small_bag(tmp_path / ("b.bag" if fmt == "ros1" else "b"), fmt)
    code, out, err = run(["bag", "info", str(bag)], capsys)
    assert code == 0, err
    assert {"mcap": "mcap", "sqlite3": "sqlite3", "ros1": "rosbag1"}[fmt] in out
    assert "1.000 s" in out  # duration: 10 steps of 0.1 s
    assert "/odom" in out and "nav_msgs/msg/Odometry" in out and "11" in out
    assert "/scan" in out and "sensor_msgs/msg/LaserScan" in out
    # rates from message intervals: 11 odometry messages 0.1 s apart, 6 scans 0.2 s apart
    assert "10.00" in out and "5.00" in out


def test_bag_info_single_mcap_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = _small_bag(tmp_path / "b", "mcap")
    f = next(bag.glob("*.mcap"))
    code, out, err = run(["bag", "info", str(f)], capsys)
    assert code == 0, err
    assert "/scan" in out


def test_map_info_willow(willow_yaml: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = run(["map", "info", str(willow_yaml)], capsys)
    assert code == 0, err
    assert "1165 x 945" in out and "58.25 x 47.25" in out and "0.05" in out
    assert "49.9 %" in out  # free fraction of the Willow map


def test_bad_bags(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run(["bag", "info", str(tmp_path / "missing.bag")], capsys)
    assert_one_line_error(code, err, "not found")
    (tmp_path / "notabag").mkdir()
    (tmp_path / "notabag" / "readme.txt").write_text("hello")
    code, _, err = run(["bag", "info", str(tmp_path / "notabag")], capsys)
    assert_one_line_error(code, err, "not a ROS 2 bag")
    fake = tmp_path / "fake.mcap"
    fake.write_text("just some text\n" * 10)
    code, _, err = run(["bag", "info", str(fake)], capsys)
    assert_one_line_error(code, err, "mcap")
    bag = _small_bag(tmp_path / "t.bag", "ros1")
    data = bag.read_bytes()
    trunc = tmp_path / "trunc.bag"
    trunc.write_bytes(data[: len(data) // 2])
    code, _, err = run(["bag", "info", str(trunc)], capsys)
    assert_one_line_error(code, err, "trunc")


def _map(tmp: Path, text: str) -> Path:
    cv2.imwrite(str(tmp / "m.pgm"), np.full((4, 4), 254, np.uint8))
    (tmp / "m.yaml").write_text(text)
    return tmp / "m.yaml"


@pytest.mark.parametrize(
    "text, needle",
    [
        ("image: m.pgm\norigin: [0, 0, 0]\n", "resolution"),
        ("image: gone.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n", "does not exist"),
        ("image: m.pgm\nresolution: 0.05\norigin: [zero, 0, 0]\n", "origin"),
    ],
)
def test_bad_maps(tmp_path: Path, text: str, needle: str, capsys: pytest.CaptureFixture[str]) -> None:
    y = _map(tmp_path, text)
    before = sorted(p.name for p in tmp_path.iterdir())
    code, _, err = run(["map", "info", str(y)], capsys)
    assert_one_line_error(code, err, needle)
    assert sorted(p.name for p in tmp_path.iterdir()) == before


def test_debug_shows_traceback(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run(["--debug", "map", "info", str(tmp_path / "nope.yaml")], capsys)
    assert code == 1 and "Traceback" in err
