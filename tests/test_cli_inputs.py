"""Bad input through the commands that read bags and databases: one line, exit 1, nothing written."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.test_cli import assert_one_line_error, run
from vprtool.core.types import Image, Odometry, Transform
from vprtool.io.bag_types import IMAGE
from vprtool.io.bags import BagWriter

T0 = 1_000_000_000


def _mapping_bag(path: Path, encoding_bad: bool = False) -> Path:
    with BagWriter(path, "mcap") as w:
        for i in range(6):
            t = T0 + i * 200_000_000
            w.write_tf(
                [Transform(t, "map", "odom", 0.0, 0.0, 0.0), Transform(t, "odom", "base_link", 0.1 * i, 0, 0)]
            )
            w.write_odometry("/odom", Odometry(t, "odom", "base_link", 0.1 * i, 0.0, 0.0))
            if encoding_bad:
                yuv = np.zeros(8 * 8 * 2, np.uint8)
                w.write_message(
                    "/cam", IMAGE, t, w.ros.raw_image_bytes("/cam", t, "cam", yuv, 8, 8, "16UC1", 16)
                )
            else:
                w.write_image("/cam", Image(t, "cam", np.full((8, 8, 3), 40 * i, np.uint8)))
    return path


def test_build_db_missing_topic(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = _mapping_bag(tmp_path / "m")
    code, _, err = run(
        ["build-db", str(bag), "--out", str(tmp_path / "db"), "--image-topic", "/nope"], capsys
    )
    assert_one_line_error(code, err, "/nope")
    assert not (tmp_path / "db").exists()


def test_build_db_unknown_encoding(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = _mapping_bag(tmp_path / "m", encoding_bad=True)
    code, _, err = run(["build-db", str(bag), "--out", str(tmp_path / "db"), "-c", "default"], capsys)
    assert_one_line_error(code, err, "16UC1")  # yuv422 is supported now; depth images are not
    assert not (tmp_path / "db").exists()


def test_relocalize_bag_without_scans(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bag = _mapping_bag(tmp_path / "m")
    import cv2

    cv2.imwrite(str(tmp_path / "m.pgm"), np.full((20, 20), 254, np.uint8))
    (tmp_path / "m.yaml").write_text("image: m.pgm\nresolution: 0.1\norigin: [0, 0, 0]\n")
    code, _, err = run(
        [
            "relocalize",
            str(bag),
            "--mode",
            "global",
            "--map",
            str(tmp_path / "m.yaml"),
            "--out",
            str(tmp_path / "r"),
        ],
        capsys,
    )
    assert_one_line_error(code, err, "laser scan")
    assert not (tmp_path / "r" / "m").exists()


def test_evaluate_run_dir_without_results(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "runs").mkdir()
    (tmp_path / "gt.csv").write_text("time_ns,x,y,yaw\n0,0,0,0\n1000000000,1,0,0\n")
    code, _, err = run(
        [
            "evaluate",
            str(tmp_path / "runs"),
            "--gt",
            str(tmp_path / "gt.csv"),
            "--out",
            str(tmp_path / "rep"),
        ],
        capsys,
    )
    assert_one_line_error(code, err, "result")
    assert not (tmp_path / "rep").exists()


def test_a_misspelt_choice_is_refused_before_anything_runs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bag = _mapping_bag(tmp_path / "m")
    code, _, err = run(
        ["build-db", str(bag), "--out", str(tmp_path / "db"), "--set", "retrieval.metric=cosin"], capsys
    )
    assert_one_line_error(code, err, "retrieval.metric must be one of euclidean, cosine")
    assert not (tmp_path / "db").exists()
