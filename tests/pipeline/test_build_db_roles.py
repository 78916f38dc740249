"""build-db on bags as robots record them: a clock that jumps back, only corrupt images, a
yawed camera, the image topic from the new ``topics`` section."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest

from tests.pipeline.test_build_db import Tiny, texture
from vprtool.config import Config
from vprtool.core.types import Image, Transform
from vprtool.errors import DatabaseError
from vprtool.io.bags import BagWriter
from vprtool.io.database import load_database
from vprtool.models import BACKBONES
from vprtool.pipeline.build_db import build_db

S = 1_000_000_000
T0 = 1_700_000_000 * S


@pytest.fixture(autouse=True)
def tiny() -> Iterator[None]:
    BACKBONES["tiny"] = Tiny
    yield
    BACKBONES.pop("tiny", None)


def _cfg() -> Config:
    c = Config()
    c.model.backbone, c.model.batch_size, c.model.device = "tiny", 4, "cpu"
    c.database.min_dist = c.database.min_yaw_deg = 0.0  # keep every image with a pose
    return c


def _bag(
    path: Path, jump_at: int | None = None, corrupt: bool = False, camera_yaw: float | None = None
) -> Path:
    """100 images at 5 Hz on /cam/compressed while the robot drives along x at 0.5 m/s; TF
    (map→odom static, odom→base_link at 50 Hz) over 30 s. ``jump_at``: from that image on,
    the camera's clock is 5 s behind (the pose lookups then land 5 s earlier, inside TF)."""
    with BagWriter(path, "mcap") as w:
        static = [Transform(T0, "map", "odom", 0.0, 0.0, 0.0)]
        if camera_yaw is not None:
            static.append(Transform(T0, "base_link", "cam", 0.1, 0.0, camera_yaw))
        w.write_tf(static, static=True)
        events: list[tuple[int, int, object]] = []
        for k in range(30 * 50):
            t = T0 + k * S // 50
            events.append((t, 0, Transform(t, "odom", "base_link", 0.5 * k / 50, 0.0, 0.0)))
        for i in range(100):
            rec = T0 + 6 * S + i * S // 5
            stamp = rec - (5 * S if jump_at is not None and i >= jump_at else 0)
            if corrupt:
                img = Image(stamp, "cam", None, format="jpeg", encoded=b"\xff\xd8\xff not a jpeg")
            else:
                ok, buf = cv2.imencode(".jpg", texture(i))
                img = Image(stamp, "cam", None, format="jpeg", encoded=buf.tobytes())
            events.append((rec, 1, img))
        events.sort(key=lambda e: (e[0], e[1]))
        for rec, kind, msg in events:
            if kind == 0:
                w.write_tf([msg])  # type: ignore[list-item]
            else:
                assert isinstance(msg, Image)
                w.write_message(
                    "/cam/compressed",
                    "sensor_msgs/msg/CompressedImage",
                    rec,
                    w.ros.compressed_image("/cam/compressed", msg, msg.encoded or b"", "jpeg"),
                )
    return path


def test_images_behind_a_backward_clock_jump_are_counted_not_rate_limited(tmp_path: Path) -> None:
    res = build_db(_bag(tmp_path / "b", jump_at=50), tmp_path / "db", _cfg())
    assert res.images_seen == 100
    assert res.out_of_order == 24  # behind the latest stamp (the 25th after the jump equals it)
    assert res.skipped_rate == 0 and res.with_pose == 100 and res.kept == 100
    rows = dict(res.summary_rows())
    assert rows["out of order (clock went back)"] == "24" and rows["skipped (rate limit)"] == "0"
    # the receive clock knows no jump
    c = _cfg()
    c.frames.time_source = "receive"
    assert build_db(tmp_path / "b", tmp_path / "db2", c).out_of_order == 0


def test_only_corrupt_images_say_so(tmp_path: Path) -> None:
    with pytest.raises(
        DatabaseError, match="all 100 images considered on /cam/compressed are corrupt images"
    ):
        build_db(_bag(tmp_path / "b", corrupt=True), tmp_path / "db", _cfg())
    assert not (tmp_path / "db").exists()


def test_camera_yaw_turns_every_heading_and_topics_image_is_read(tmp_path: Path) -> None:
    plain = build_db(_bag(tmp_path / "a", camera_yaw=0.0), tmp_path / "da", _cfg())
    assert plain.camera_yaw == 0.0 and "TF base_link→cam" in plain.camera_mount
    c = _cfg()
    c.topics.image = "/cam/compressed"
    side = build_db(_bag(tmp_path / "b", camera_yaw=1.2), tmp_path / "db", c)
    a, b = load_database(tmp_path / "da"), load_database(tmp_path / "db")
    np.testing.assert_allclose(b.poses[:, :2], a.poses[:, :2])
    np.testing.assert_allclose(b.poses[:, 2], a.poses[:, 2] + 1.2, atol=1e-9)
    assert side.camera_yaw == pytest.approx(1.2) and b.meta["camera_yaw"] == pytest.approx(1.2)
    # given by hand, it wins over TF; without TF for the camera the summary says so
    c.frames.camera_pose = "0,0,-0.5"
    assert build_db(tmp_path / "b", tmp_path / "dc", c).camera_yaw == pytest.approx(-0.5)
    none = build_db(_bag(tmp_path / "n"), tmp_path / "dn", _cfg())
    assert none.camera_yaw == 0.0 and "--set frames.camera_pose=x,y,yaw" in none.camera_mount
