"""CARMEN log parser on a handwritten snippet (PARAM, ODOM, FLASER, NEFF, max-range markers)."""

from __future__ import annotations

import gzip
import math
from pathlib import Path

import numpy as np
import pytest

from vprtool.errors import BagError
from vprtool.io.carmen import (
    CarmenLaser,
    CarmenNeff,
    CarmenOdom,
    CarmenParam,
    CarmenTruePos,
    carmen_info,
    flaser_geometry,
    iter_carmen,
    laser_to_scan,
)

SNIPPET = """\
# message formats defined: PARAM SYNC ODOM FLASER RLASER TRUEPOS
# PARAM param_name param_value
PARAM robot_frontlaser_offset 0.0 nohost 0
PARAM robot_use_laser on 1071078718.46 merci 1071078718.46
ODOM 0.5 -0.25 0.1 0.3 -0.02 0 10.5 pippo 10.51
FLASER 5 1.0 2.5 81.83 0.0 49.99 1.5 -2.0 0.785398 1.5 -2.0 0.785398 11.25 pippo 11.26
NEFF 14.8386
SYNC something we do not know
TRUEPOS 1 2 0.5 1.1 2.1 0.4 12.0 sim 12.0
PARAM robot_front_laser_max 40.0 12.5 merci 12.5

FLASER 3 39.99 40.0 81.91 2.0 3.0 -1.5 2.1 3.1 -1.4 13.0 pippo 13.0
ROBOTLASER1 0 -1.5708 3.14159 0.0174533 20.0 0.01 0 3 1.0 25.0 2.0 0 4.0 5.0 0.1 4.0 5.0 0.1 0.2 0.0 0.3 0.3 0.0 14.0 host 14.0
"""


def _write(tmp_path: Path, text: str, gz: bool = False) -> Path:
    if gz:
        p = tmp_path / "snippet.log.gz"
        with gzip.open(p, "wt") as f:
            f.write(text)
    else:
        p = tmp_path / "snippet.log"
        p.write_text(text)
    return p


def test_snippet_records_and_values(tmp_path: Path) -> None:
    stats: dict[str, int] = {}
    recs = list(iter_carmen(_write(tmp_path, SNIPPET), stats=stats))
    kinds = [type(r).__name__ for r in recs]
    assert kinds == [
        "CarmenParam",
        "CarmenParam",
        "CarmenOdom",
        "CarmenLaser",
        "CarmenNeff",
        "CarmenTruePos",
        "CarmenParam",
        "CarmenLaser",
        "CarmenLaser",
    ]
    assert stats == {
        "comment": 2,
        "PARAM": 3,
        "ODOM": 1,
        "FLASER": 2,
        "NEFF": 1,
        "unknown": 1,
        "TRUEPOS": 1,
        "ROBOTLASER1": 1,
    }
    p0 = recs[0]
    assert isinstance(p0, CarmenParam) and p0.name == "robot_frontlaser_offset" and p0.as_float() == 0.0
    assert isinstance(recs[1], CarmenParam) and recs[1].as_float() is None and recs[1].value == "on"

    od = recs[2]
    assert isinstance(od, CarmenOdom)
    assert (od.x, od.y, od.theta, od.tv, od.rv, od.t_s) == (0.5, -0.25, 0.1, 0.3, -0.02, 10.5)

    las = recs[3]
    assert isinstance(las, CarmenLaser) and las.kind == "FLASER"
    # 81.83 is the SICK overflow marker; 49.99 is below the default 50 m no-return threshold.
    np.testing.assert_array_equal(las.ranges, np.array([1.0, 2.5, np.inf, 0.0, 49.99], dtype=np.float32))
    assert las.ranges.dtype == np.float32
    assert las.pose == (1.5, -2.0, 0.785398) and las.odom_pose == (1.5, -2.0, 0.785398)
    assert las.t_s == 11.25 and las.host == "pippo" and las.logger_t_s == 11.26 and las.line == 6
    assert las.start_angle is None

    neff = recs[4]
    assert isinstance(neff, CarmenNeff) and neff.value == pytest.approx(14.8386)
    assert neff.after_t_s == 11.25

    tp = recs[5]
    assert isinstance(tp, CarmenTruePos) and tp.pose == (1.0, 2.0, 0.5) and tp.odom_pose == (1.1, 2.1, 0.4)

    # After "PARAM robot_front_laser_max 40.0" readings >= 40 m are no-returns.
    las2 = recs[7]
    assert isinstance(las2, CarmenLaser)
    np.testing.assert_array_equal(las2.ranges, np.array([39.99, np.inf, np.inf], dtype=np.float32))
    assert las2.logger_t_s == 13.0

    rl = recs[8]
    assert isinstance(rl, CarmenLaser) and rl.kind == "ROBOTLASER1"
    assert rl.start_angle == pytest.approx(-math.pi / 2, abs=1e-5)
    assert rl.fov == pytest.approx(math.pi, abs=1e-5)
    assert rl.angle_increment == pytest.approx(math.radians(1.0), abs=1e-7)
    assert rl.max_range == 20.0
    # 25 m is beyond this line's own 20 m maximum.
    np.testing.assert_array_equal(rl.ranges, np.array([1.0, np.inf, 2.0], dtype=np.float32))
    assert rl.pose == (4.0, 5.0, 0.1) and rl.t_s == 14.0


def test_gzip_equals_plain_and_kinds_filter(tmp_path: Path) -> None:
    plain = list(iter_carmen(_write(tmp_path, SNIPPET), kinds=("FLASER",)))
    gz = list(iter_carmen(_write(tmp_path, SNIPPET, gz=True), kinds=("FLASER",)))
    assert len(plain) == len(gz) == 2
    for a, b in zip(plain, gz, strict=True):
        assert isinstance(a, CarmenLaser) and isinstance(b, CarmenLaser)
        np.testing.assert_array_equal(a.ranges, b.ranges)
        assert a.pose == b.pose and a.t_s == b.t_s
    # The PARAM still lowers the no-return threshold when PARAM lines are not yielded.
    assert np.isinf(plain[1].ranges[1])


def test_explicit_no_return_threshold(tmp_path: Path) -> None:
    recs = [r for r in iter_carmen(_write(tmp_path, SNIPPET), no_return_m=2.0) if isinstance(r, CarmenLaser)]
    np.testing.assert_array_equal(
        recs[0].ranges, np.array([1.0, np.inf, np.inf, 0.0, np.inf], dtype=np.float32)
    )
    # An explicit threshold is not overridden by the log's PARAM.
    np.testing.assert_array_equal(recs[1].ranges, np.array([np.inf, np.inf, np.inf], dtype=np.float32))


def test_malformed_lines(tmp_path: Path) -> None:
    bad = SNIPPET.replace("FLASER 3 39.99 40.0", "FLASER 3 39.99 forty")
    p = _write(tmp_path, bad)
    with pytest.raises(BagError, match=r"line 12: .*not a number"):
        list(iter_carmen(p))
    stats: dict[str, int] = {}
    recs = [r for r in iter_carmen(p, strict=False, stats=stats) if isinstance(r, CarmenLaser)]
    assert len(recs) == 2 and stats["malformed"] == 1
    short = _write(tmp_path, "FLASER 180 1.0 2.0 3.0\n")
    with pytest.raises(BagError, match="180 beams but has 5 fields"):
        list(iter_carmen(short))


def test_missing_truncated_and_folder(tmp_path: Path) -> None:
    with pytest.raises(BagError, match="not found"):
        list(iter_carmen(tmp_path / "nope.log.gz"))
    with pytest.raises(BagError, match="folder"):
        list(iter_carmen(tmp_path))
    gz = _write(tmp_path, SNIPPET * 50, gz=True)
    data = gz.read_bytes()
    cut = tmp_path / "cut.log.gz"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(BagError, match="truncated or corrupt"):
        list(iter_carmen(cut))


def test_flaser_geometry() -> None:
    a0, inc = flaser_geometry(180)
    assert a0 == pytest.approx(-math.pi / 2) and inc == pytest.approx(math.radians(1.0))
    a0, inc = flaser_geometry(181)
    assert inc == pytest.approx(math.radians(1.0)) and a0 + 180 * inc == pytest.approx(math.pi / 2)
    a0, inc = flaser_geometry(360)
    assert inc == pytest.approx(math.radians(0.5))
    a0, inc = flaser_geometry(361)
    assert inc == pytest.approx(math.radians(0.5))
    a0, inc = flaser_geometry(90, fov_deg=90.0, first_deg=10.0)
    assert a0 == pytest.approx(math.radians(10.0)) and inc == pytest.approx(math.radians(1.0))


def test_laser_to_scan(tmp_path: Path) -> None:
    recs = [r for r in iter_carmen(_write(tmp_path, SNIPPET)) if isinstance(r, CarmenLaser)]
    s = laser_to_scan(recs[0], fov_deg=180.0)
    assert s.t_ns == 11_250_000_000 and s.frame_id == "laser"
    np.testing.assert_allclose(s.angles(), np.radians([-90.0, -45.0, 0.0, 45.0, 90.0]))
    # inf (no return) and 0 (failed reading) are invalid beams.
    assert list(s.valid()) == [True, True, False, False, True]
    s2 = laser_to_scan(recs[2], t_ns=5)
    assert s2.t_ns == 5 and s2.angle_min == pytest.approx(-1.5708) and s2.range_max == 20.0
    assert s2.angle_increment == pytest.approx(0.0174533)


def test_carmen_info(tmp_path: Path) -> None:
    info = carmen_info(_write(tmp_path, SNIPPET))
    assert info.scans == 2 and info.beams == [3, 5]
    assert info.t_start_s == 11.25 and info.t_end_s == 13.0 and info.duration_s == pytest.approx(1.75)
    assert info.no_return_beams == 3 and info.max_finite_range == pytest.approx(49.99, abs=1e-4)
    assert info.params["robot_front_laser_max"] == "40.0" and info.non_monotonic == 0


def test_a_corrupt_coordinate_is_an_error_naming_the_line(tmp_path: Path) -> None:
    # issue 17: x = 1e7 in one FLASER line made the import loop forever
    bad = SNIPPET.replace("2.0 3.0 -1.5 2.1 3.1 -1.4 13.0", "1e7 3.0 -1.5 2.1 3.1 -1.4 13.0")
    with pytest.raises(
        BagError, match=r"line 12: FLASER laser pose x = 1e\+07 m is out of range.*--skip-malformed"
    ):
        list(iter_carmen(_write(tmp_path, bad)))
    stamp = SNIPPET.replace("-1.4 13.0 pippo", "-1.4 1e15 pippo")
    with pytest.raises(BagError, match=r"line 12: timestamp 1e\+15 s is out of range"):
        list(iter_carmen(_write(tmp_path, stamp)))
    odom = SNIPPET.replace("ODOM 0.5 -0.25 0.1", "ODOM 0.5 -3e9 0.1")
    with pytest.raises(BagError, match=r"line 5: ODOM pose y = -3e\+09 m"):
        list(iter_carmen(_write(tmp_path, odom)))
