"""Bad input to the bag layer: every case is a BagError whose message says what and how to fix."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest

from vprtool.core.types import Image, LaserScan, Odometry
from vprtool.errors import BagError
from vprtool.io.bags import IMAGE, IMAGE_TYPES, BagWriter, open_bag

FORMATS = ["mcap", "sqlite3", "ros1"]
T0 = 1_700_000_000_000_000_000


def bag_path(tmp_path: Path, fmt: str, name: str = "bag") -> Path:
    return tmp_path / (f"{name}.bag" if fmt == "ros1" else name)


def small_bag(path: Path, fmt: str, n: int = 40) -> None:
    """Enough messages that the storage spans several pages/records."""
    with BagWriter(path, fmt) as w:
        for k in range(n):
            t = T0 + k * 100_000_000
            ranges = np.full(360, 1.0 + k, dtype=np.float32)
            w.write_scan("/scan", LaserScan(t, "laser", -3.14, 0.0175, 0.1, 20.0, ranges))
            w.write_odometry("/odom", Odometry(t, "odom", "base_link", 0.1 * k, 0.0, 0.0))


def storage_file(path: Path, fmt: str) -> Path:
    if fmt == "ros1":
        return path
    return next(p for p in path.iterdir() if p.suffix in (".mcap", ".db3"))


def test_missing_path(tmp_path: Path) -> None:
    with pytest.raises(BagError, match=r"bag not found: .*nope\.bag; check the path"):
        open_bag(tmp_path / "nope.bag")


def test_folder_that_is_not_a_bag(tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(BagError, match=r"is a folder but not a ROS 2 bag: it has no metadata\.yaml"):
        open_bag(tmp_path)


def test_text_file_renamed_mcap(tmp_path: Path) -> None:
    p = tmp_path / "fake.mcap"
    p.write_text("this is not a bag\n")
    with pytest.raises(BagError, match=r"fake\.mcap is not a bag: .*starts with b'this is not '"):
        open_bag(p)


def test_empty_file(tmp_path: Path) -> None:
    p = tmp_path / "empty.bag"
    p.touch()
    with pytest.raises(BagError, match=r"is empty \(0 bytes\)"):
        open_bag(p)


def test_unreadable_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    p = tmp_path / "locked.bag"
    small_bag(p, "ros1", n=2)
    real_open = Path.open

    def deny(self: Path, *args: object, **kwargs: object):  # type: ignore[no-untyped-def]
        # Tests run as root in CI, where chmod 000 does not stop reads: simulate it.
        if self == p:
            raise PermissionError(13, "Permission denied")
        return real_open(self, *args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(Path, "open", deny)
    with pytest.raises(BagError, match=r"cannot read bag .*locked\.bag: permission denied"):
        open_bag(p)


@pytest.mark.parametrize("fmt", FORMATS)
@pytest.mark.parametrize("keep", [0.5, 0.97])
def test_truncated_bag(tmp_path: Path, fmt: str, keep: float) -> None:
    src = bag_path(tmp_path / "src", fmt)
    small_bag(src, fmt)
    dst = bag_path(tmp_path / "dst", fmt)
    if fmt == "ros1":
        dst.parent.mkdir()
        shutil.copy(src, dst)
    else:
        shutil.copytree(src, dst)
    f = storage_file(dst, fmt)
    data = f.read_bytes()
    f.write_bytes(data[: int(len(data) * keep)])
    with pytest.raises(BagError, match=r"may be truncated .* copy it again") as exc:
        with open_bag(dst) as bag:
            for _ in bag.messages():
                pass
    assert "\n" not in str(exc.value)


@pytest.mark.parametrize("fmt", FORMATS)
def test_missing_topic(tmp_path: Path, fmt: str) -> None:
    p = bag_path(tmp_path, fmt)
    small_bag(p, fmt, n=2)
    with open_bag(p) as bag:
        with pytest.raises(BagError, match=r"topic /scan_front is not in .*topics in this bag: /odom, /scan"):
            bag.messages(["/scan_front"])  # fails at the call, not at the first next()
        with pytest.raises(
            BagError, match=r"no image topic .* topics in this bag: /odom \(nav_msgs/msg/Odometry\)"
        ):
            bag.resolve_topic(None, IMAGE_TYPES, "image")
        with pytest.raises(
            BagError, match=r"image topics .* in this bag: none; choose one with --image-topic"
        ):
            bag.resolve_topic("/camera", IMAGE_TYPES, "image")


@pytest.mark.parametrize("fmt", FORMATS)
def test_unknown_image_encoding(tmp_path: Path, fmt: str) -> None:
    p = bag_path(tmp_path, fmt)
    with BagWriter(p, fmt) as w:
        w.write_image("/cam", Image(T0, "cam", np.zeros((4, 4, 3), np.uint8)), compressed=False)
        depth = np.zeros(4 * 4 * 4, np.uint8)  # yuv422 is supported now; float depth is not
        w.write_message(
            "/cam", IMAGE, T0 + 1, w.ros.raw_image_bytes("/cam", T0 + 1, "cam", depth, 4, 4, "32FC1", 16)
        )
    with open_bag(p) as bag:
        it = bag.messages("/cam")
        assert next(it)[2].format == "rgb8"
        with pytest.raises(
            BagError,
            match=r"topic /cam: raw image encoding '32FC1' is not supported \(supported: rgb8, bgr8, rgba8, bgra8, mono8",
        ):
            next(it)


def test_unsupported_message_type(tmp_path: Path) -> None:
    p = tmp_path / "bag"
    with BagWriter(p, "mcap") as w:
        msg = w.typestore.types["std_msgs/msg/String"](data="hi")
        w.write_message("/chatter", "std_msgs/msg/String", T0, msg)
    with open_bag(p) as bag:
        assert bag.topics["/chatter"].msgtype == "std_msgs/msg/String"
        assert list(bag.messages()) == []  # only decodable topics by default
        with pytest.raises(
            BagError, match=r"/chatter has type std_msgs/msg/String, which vprtool cannot decode"
        ):
            list(bag.messages("/chatter"))


def test_writer_refuses_existing_path_and_bad_format(tmp_path: Path) -> None:
    (tmp_path / "bag").mkdir()
    with pytest.raises(BagError, match=r"already exists; remove it or choose another"):
        BagWriter(tmp_path / "bag", "mcap")
    with pytest.raises(BagError, match=r"unknown bag format 'db3'; choose one of mcap, sqlite3, ros1"):
        BagWriter(tmp_path / "other", "db3")
    with pytest.raises(BagError, match="negative time"), BagWriter(tmp_path / "neg", "mcap") as w:
        w.write_odometry("/odom", Odometry(-1, "odom", "base_link", 0, 0, 0))
    assert not (tmp_path / "neg").exists()
