"""Bag round trips through MCAP, sqlite3 and ROS 1, plus topic resolution, TF and atomicity."""

from __future__ import annotations

import hashlib
import itertools
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from vprtool.core.types import Image, LaserScan, Odometry, PoseStamped, Transform
from vprtool.errors import BagError
from vprtool.io.bags import (
    COMPRESSED_IMAGE,
    IMAGE,
    IMAGE_TYPES,
    POSE_TYPES,
    SCAN_TYPES,
    BagWriter,
    decode_image,
    open_bag,
)

FORMATS = ["mcap", "sqlite3", "ros1"]
S = 1_000_000_000
T0 = 1_700_000_000 * S + 123  # odd nanoseconds survive the sec/nanosec split
N = 6


def bag_path(tmp_path: Path, fmt: str, name: str = "bag") -> Path:
    return tmp_path / (f"{name}.bag" if fmt == "ros1" else name)


def t_of(k: int) -> int:
    return T0 + k * S // 5  # 5 Hz


def scan(k: int) -> LaserScan:
    r = np.linspace(0.5, 5.0, 90, dtype=np.float32) + np.float32(k)
    r[3], r[7], r[8] = np.nan, np.inf, -np.inf
    return LaserScan(t_of(k), "laser", -math.pi / 2, math.pi / 89, 0.05, 12.0, r, math.pi / 2, 0.1, 1e-4)


def odom(k: int) -> Odometry:
    return Odometry(t_of(k), "odom", "base_link", 0.1 * k, -0.2 * k, 3.0 - 1.3 * k, 0.25, 0.0, -0.4)


def picture(k: int) -> np.ndarray:
    """A smooth RGB test picture (JPEG-friendly) that differs per frame and per channel."""
    yy, xx = np.mgrid[0:48, 0:64]
    r = (xx * 4 + k * 10) % 256
    g = (yy * 5) % 256
    b = np.full_like(xx, 40 + 30 * k)
    return np.stack([r, g, b], axis=-1).astype(np.uint8)


def cov(k: int) -> np.ndarray:
    c = np.arange(36, dtype=np.float64).reshape(6, 6) * 0.01 + k
    return c


def write_all(path: Path, fmt: str) -> None:
    with BagWriter(path, fmt) as w:
        w.write_tf([Transform(t_of(0), "map", "odom", 1.0, 2.0, 0.5)], static=True)
        for k in range(N):
            w.write_scan("/scan", scan(k))
            w.write_odometry("/odom", odom(k))
            w.write_tf(
                [
                    Transform(t_of(k), "odom", "base_link", 0.1 * k, -0.2 * k, 3.0 - 1.3 * k),
                    Transform(t_of(k), "base_link", "laser", 0.2, 0.0, 0.0, z=0.3),
                ]
            )
            img = Image(t_of(k), "camera", picture(k))
            w.write_image("/camera/image_raw", img, compressed=False)
            w.write_image("/camera/image_raw/compressed", img, jpeg_quality=95)
            ok, png = cv2.imencode(".png", cv2.cvtColor(picture(k), cv2.COLOR_RGB2BGR))
            assert ok
            w.write_image("/camera/png", Image(t_of(k), "camera", None, "png", png.tobytes()))
            w.write_pose("/goal", PoseStamped(t_of(k), "map", 1.0 + k, -1.0, -2.5 + k))
            w.write_pose(
                "/initialpose",
                PoseStamped(t_of(k), "map", -1.0, 2.0 * k, 0.4 * k, cov(k)),
                with_covariance=True,
            )


@pytest.fixture(scope="module", params=FORMATS)
def written(request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory) -> tuple[str, Path]:
    fmt = request.param
    path = bag_path(tmp_path_factory.mktemp(fmt), fmt)
    write_all(path, fmt)
    return fmt, path


def test_info_topics_and_normalised_types(written: tuple[str, Path]) -> None:
    fmt, path = written
    with open_bag(path) as bag:
        assert bag.storage == {"mcap": "mcap", "sqlite3": "sqlite3", "ros1": "rosbag1"}[fmt]
        assert bag.start_ns == t_of(0) and bag.end_ns == t_of(N - 1)
        assert bag.duration_s == pytest.approx((N - 1) / 5)
        types = {t.name: t.msgtype for t in bag.topics.values()}
        assert types == {
            "/scan": "sensor_msgs/msg/LaserScan",
            "/odom": "nav_msgs/msg/Odometry",
            "/tf": "tf2_msgs/msg/TFMessage",
            "/tf_static": "tf2_msgs/msg/TFMessage",
            "/camera/image_raw": "sensor_msgs/msg/Image",
            "/camera/image_raw/compressed": "sensor_msgs/msg/CompressedImage",
            "/camera/png": "sensor_msgs/msg/CompressedImage",
            "/goal": "geometry_msgs/msg/PoseStamped",
            "/initialpose": "geometry_msgs/msg/PoseWithCovarianceStamped",
        }
        info = bag.info()
        assert info.message_count == 8 * N + 1
        by = {t.name: t for t in info.topics}
        assert by["/scan"].count == N and by["/tf_static"].count == 1
        assert by["/scan"].rate_hz == pytest.approx(5.0)
        assert info.to_dict()["topics"][0]["name"] == info.topics[0].name


def test_scan_odom_pose_round_trip(written: tuple[str, Path]) -> None:
    _, path = written
    with open_bag(path) as bag:
        got = list(bag.messages(["/scan", "/odom", "/goal", "/initialpose"]))
    assert len(got) == 4 * N
    assert [t for _, t, _ in got] == sorted(t for _, t, _ in got)
    by: dict[str, list] = {}
    for topic, t, m in got:
        assert t == m.t_ns
        by.setdefault(topic, []).append(m)
    for k in range(N):
        s, want = by["/scan"][k], scan(k)
        assert s.ranges.dtype == np.float32
        np.testing.assert_array_equal(s.ranges, want.ranges)  # NaN and +-inf kept in place
        assert (s.frame_id, s.t_ns) == ("laser", t_of(k))
        assert s.angle_min == pytest.approx(-math.pi / 2) and s.angle_max == pytest.approx(math.pi / 2)
        assert s.angle_increment == pytest.approx(math.pi / 89, rel=1e-6)
        assert (s.range_min, s.range_max) == pytest.approx((0.05, 12.0))
        assert (s.scan_time, s.time_increment) == pytest.approx((0.1, 1e-4))
        o = by["/odom"][k]
        assert (o.frame_id, o.child_frame_id) == ("odom", "base_link")
        assert (o.x, o.y) == pytest.approx((0.1 * k, -0.2 * k), abs=1e-12)
        assert math.remainder(o.yaw - (3.0 - 1.3 * k), 2 * math.pi) == pytest.approx(0.0, abs=1e-12)
        assert (o.vx, o.vy, o.wz) == pytest.approx((0.25, 0.0, -0.4))
        g = by["/goal"][k]
        assert (g.frame_id, g.x, g.y, g.covariance) == ("map", 1.0 + k, -1.0, None)
        assert math.remainder(g.yaw - (-2.5 + k), 2 * math.pi) == pytest.approx(0.0, abs=1e-12)
        p = by["/initialpose"][k]
        assert (p.x, p.y, p.yaw) == pytest.approx((-1.0, 2.0 * k, 0.4 * k), abs=1e-12)
        np.testing.assert_array_equal(p.covariance, cov(k))


def test_images_round_trip(written: tuple[str, Path]) -> None:
    _, path = written
    with open_bag(path) as bag:
        raw = [m for _, _, m in bag.messages("/camera/image_raw")]
        jpg = [m for _, _, m in bag.messages("/camera/image_raw/compressed")]
        png = [m for _, _, m in bag.messages("/camera/png")]
        assert bag.corrupt_images == 0
    for k in range(N):
        want = picture(k)
        assert raw[k].format == "rgb8" and raw[k].encoded is None
        np.testing.assert_array_equal(raw[k].rgb, want)
        assert raw[k].rgb.flags.writeable and raw[k].frame_id == "camera"
        assert jpg[k].format == "jpeg" and jpg[k].encoded[:2] == b"\xff\xd8"
        assert jpg[k].rgb.shape == (48, 64, 3)
        err = np.abs(jpg[k].rgb.astype(int) - want.astype(int))
        assert err.mean() < 3.0, err.mean()
        # Channel order survives (a BGR/RGB swap would move the means by ~100).
        assert np.abs(jpg[k].rgb.mean(axis=(0, 1)) - want.mean(axis=(0, 1))).max() < 2.0
        assert png[k].format == "png"
        np.testing.assert_array_equal(png[k].rgb, want)


def test_tf_round_trip_and_read_tf(written: tuple[str, Path]) -> None:
    _, path = written
    with open_bag(path) as bag:
        msgs = list(bag.messages("/tf"))
        assert len(msgs) == N
        tfs = msgs[2][2]
        assert [(x.parent, x.child) for x in tfs] == [("odom", "base_link"), ("base_link", "laser")]
        assert tfs[1].z == pytest.approx(0.3) and tfs[0].t_ns == t_of(2)
        buf = bag.read_tf()
    assert buf.frames == ["base_link", "laser", "map", "odom"]
    assert buf.edges() == [
        ("base_link", "laser", False, N),
        ("map", "odom", True, 1),
        ("odom", "base_link", False, N),
    ]
    # map→odom (1, 2, 0.5) ⊕ odom→base_link at k = 3.
    k = 3
    bx, by_, byaw = 0.1 * k, -0.2 * k, 3.0 - 1.3 * k
    want = (
        1.0 + math.cos(0.5) * bx - math.sin(0.5) * by_,
        2.0 + math.sin(0.5) * bx + math.cos(0.5) * by_,
        0.5 + byaw,
    )
    got = buf.lookup("map", "base_link", t_of(k))
    assert got[:2] == pytest.approx(want[:2], abs=1e-12)
    assert math.remainder(got[2] - want[2], 2 * math.pi) == pytest.approx(0.0, abs=1e-12)


def test_time_window_is_inclusive_and_stream_is_lazy(written: tuple[str, Path]) -> None:
    _, path = written
    with open_bag(path) as bag:
        sel = [t for _, t, _ in bag.messages("/scan", start_ns=t_of(1), end_ns=t_of(3))]
        assert sel == [t_of(1), t_of(2), t_of(3)]
        it = bag.messages(None)
        first = list(itertools.islice(it, 3))
        assert [t for _, t, _ in first] == [t_of(0)] * 3
        everything = list(bag.messages())
        assert len(everything) == 8 * N + 1


def test_decode_images_false_then_decode(written: tuple[str, Path]) -> None:
    _, path = written
    with open_bag(path) as bag:
        lazy = [m for _, _, m in bag.messages(["/camera/png"], decode_images=False)]
    assert all(m.rgb is None and m.format == "png" for m in lazy)
    full = decode_image(lazy[2])
    np.testing.assert_array_equal(full.rgb, picture(2))


def test_resolve_topic(written: tuple[str, Path]) -> None:
    _, path = written
    with open_bag(path) as bag:
        assert bag.resolve_topic(None, SCAN_TYPES, "scan") == "/scan"
        assert bag.resolve_topic("/camera/png", IMAGE_TYPES, "image") == "/camera/png"
        assert bag.topics_of_type("sensor_msgs/Image", COMPRESSED_IMAGE) == [
            "/camera/image_raw",
            "/camera/image_raw/compressed",
            "/camera/png",
        ]
        with pytest.raises(
            BagError,
            match=r"several image topics: /camera/image_raw, /camera/image_raw/compressed, "
            r"/camera/png; choose one with --image-topic",
        ):
            bag.resolve_topic(None, IMAGE_TYPES, "image")
        with pytest.raises(BagError, match=r"topic /cam is not in .*image topics .*: /camera/image_raw, "):
            bag.resolve_topic("/cam", IMAGE_TYPES, "image")
        with pytest.raises(BagError, match=r"/odom .* has type nav_msgs/msg/Odometry, not a pose type"):
            bag.resolve_topic("/odom", POSE_TYPES, "pose")
        with pytest.raises(BagError, match=r"no ground truth topic .* topics in this bag: /camera"):
            bag.resolve_topic(None, ("geometry_msgs/msg/TransformStamped",), "ground truth")


@pytest.mark.parametrize("fmt", FORMATS)
def test_raw_encodings(tmp_path: Path, fmt: str) -> None:
    rgb = picture(1)
    bgr = rgb[:, :, ::-1]
    alpha = np.full(rgb.shape[:2] + (1,), 7, np.uint8)
    gray = rgb[:, :, :1]
    padded = np.zeros((48, 64 * 3 + 8), np.uint8)  # rows padded to a larger step
    padded[:, : 64 * 3] = rgb.reshape(48, -1)
    cases = {
        "bgr8": (bgr, 3),
        "rgba8": (np.concatenate([rgb, alpha], axis=2), 4),
        "bgra8": (np.concatenate([bgr, alpha], axis=2), 4),
        "mono8": (gray, 1),
    }
    path = bag_path(tmp_path, fmt)
    with BagWriter(path, fmt) as w:
        for i, (enc, (px, ch)) in enumerate(cases.items()):
            msg = w.ros.raw_image_bytes(f"/{enc}", T0 + i, "cam", px, 48, 64, enc, 64 * ch)
            w.write_message(f"/{enc}", IMAGE, T0 + i, msg)
        msg = w.ros.raw_image_bytes("/padded", T0 + 9, "cam", padded, 48, 64, "rgb8", 64 * 3 + 8)
        w.write_message("/padded", IMAGE, T0 + 9, msg)
    with open_bag(path) as bag:
        got = {topic: m for topic, _, m in bag.messages()}
    for enc in ("bgr8", "rgba8", "bgra8"):
        assert got[f"/{enc}"].format == enc
        np.testing.assert_array_equal(got[f"/{enc}"].rgb, rgb)
    np.testing.assert_array_equal(got["/mono8"].rgb, np.repeat(gray, 3, axis=2))
    np.testing.assert_array_equal(got["/padded"].rgb, rgb)


@pytest.mark.parametrize("fmt", FORMATS)
def test_corrupt_compressed_image_does_not_stop_the_stream(tmp_path: Path, fmt: str) -> None:
    path = bag_path(tmp_path, fmt)
    with BagWriter(path, fmt) as w:
        w.write_image("/img", Image(T0, "cam", picture(0)))
        good = Image(T0 + 1, "cam", picture(1)).rgb
        ok, jpg = cv2.imencode(".jpg", good)
        broken = jpg.tobytes()[:40]  # a JPEG cut short
        w.write_image("/img", Image(T0 + 1, "cam", None, "jpeg", broken))
        w.write_image("/img", Image(T0 + 2, "cam", picture(2)))
    with open_bag(path) as bag:
        got = [m for _, _, m in bag.messages("/img")]
        assert bag.corrupt_images == 1
    assert [m.format for m in got] == ["jpeg", "corrupt", "jpeg"]
    assert got[1].rgb is None and got[1].encoded == broken
    assert got[2].rgb is not None


def test_single_file_and_folder_without_metadata(tmp_path: Path) -> None:
    for fmt, ext in (("mcap", ".mcap"), ("sqlite3", ".db3")):
        path = bag_path(tmp_path, fmt, name=f"b_{fmt}")
        with BagWriter(path, fmt) as w:
            w.write_scan("/scan", scan(0))
            w.write_scan("/scan", scan(1))
        single = path / f"b_{fmt}{ext}"
        assert single.is_file()
        with open_bag(single) as bag:
            assert bag.storage == fmt
            assert [t for _, t, _ in bag.messages("/scan")] == [t_of(0), t_of(1)]
        (path / "metadata.yaml").unlink()
        with open_bag(path) as bag:
            assert bag.storage == fmt and bag.topics["/scan"].count == 2


def test_file_with_unexpected_suffix_is_sniffed(tmp_path: Path) -> None:
    path = tmp_path / "run.bag"
    with BagWriter(path, "ros1") as w:
        w.write_odometry("/odom", odom(0))
    moved = tmp_path / "run.bag.copy"
    path.rename(moved)
    with open_bag(moved) as bag:
        assert bag.storage == "rosbag1"
        assert [m.x for _, _, m in bag.messages("/odom")] == [0.0]


def tree_digest(path: Path) -> str:
    h = hashlib.sha256()
    for f in sorted(path.rglob("*")) if path.is_dir() else [path]:
        if f.is_file():
            h.update(f.relative_to(path.parent).as_posix().encode())
            h.update(f.read_bytes())
    return h.hexdigest()


@pytest.mark.parametrize("fmt", FORMATS)
def test_writer_is_deterministic(tmp_path: Path, fmt: str) -> None:
    a = bag_path(tmp_path / "a", fmt)
    b = bag_path(tmp_path / "b", fmt)
    write_all(a, fmt)
    write_all(b, fmt)
    assert tree_digest(a) == tree_digest(b)


@pytest.mark.parametrize("fmt", FORMATS)
def test_writer_is_atomic(tmp_path: Path, fmt: str) -> None:
    path = bag_path(tmp_path, fmt)
    with pytest.raises(RuntimeError), BagWriter(path, fmt) as w:
        w.write_scan("/scan", scan(0))
        assert not path.exists()  # nothing at the target while writing
        raise RuntimeError("interrupted")
    assert not path.exists()
    assert list(tmp_path.iterdir()) == []  # temporary sibling removed too


def test_tf_static_qos_and_latching(tmp_path: Path) -> None:
    from rosbags.highlevel import AnyReader
    from rosbags.interfaces import QosDurability

    for fmt in ("mcap", "ros1"):
        path = bag_path(tmp_path, fmt)
        with BagWriter(path, fmt) as w:
            w.write_tf([Transform(T0, "map", "odom", 0, 0, 0)], static=True)
            w.write_tf([Transform(T0, "odom", "base_link", 0, 0, 0)])
        with AnyReader([path]) as r:
            ext = {c.topic: c.ext for c in r.connections}
        if fmt == "mcap":
            assert ext["/tf_static"].offered_qos_profiles[0].durability == QosDurability.TRANSIENT_LOCAL
            assert ext["/tf"].offered_qos_profiles == []
        else:
            assert ext["/tf_static"].latching == 1 and ext["/tf"].latching is None


def test_overwrite(tmp_path: Path) -> None:
    path = tmp_path / "bag"
    with BagWriter(path, "mcap") as w:
        w.write_scan("/scan", scan(0))
    with BagWriter(path, "mcap", overwrite=True) as w:
        w.write_odometry("/odom", odom(0))
    with open_bag(path) as bag:
        assert list(bag.topics) == ["/odom"]


@pytest.mark.parametrize("fmt", FORMATS)
def test_empty_bag(tmp_path: Path, fmt: str) -> None:
    path = bag_path(tmp_path, fmt)
    with BagWriter(path, fmt):
        pass
    with open_bag(path) as bag:
        assert (bag.start_ns, bag.end_ns, bag.duration_s, bag.topics) == (0, 0, 0.0, {})
        assert list(bag.messages()) == [] and bag.read_tf().frames == []


CORRIDOR = Path(__file__).resolve().parents[2].parent / "shared" / "datasets" / "corridor" / "ref"


@pytest.mark.skipif(not CORRIDOR.is_dir(), reason="real corridor images (../shared/datasets) not present")
def test_real_jpeg_bytes_pass_through_unchanged(tmp_path: Path) -> None:
    files = sorted(CORRIDOR.glob("*.jpg"))[:3]
    assert files
    path = tmp_path / "bag"
    with BagWriter(path, "mcap") as w:
        for k, f in enumerate(files):
            w.write_image("/camera/compressed", Image(t_of(k), "camera", None, "jpeg", f.read_bytes()))
    with open_bag(path) as bag:
        got = [m for _, _, m in bag.messages("/camera/compressed")]
    for f, m in zip(files, got, strict=True):
        assert m.encoded == f.read_bytes()
        want = cv2.cvtColor(cv2.imread(str(f), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
        np.testing.assert_array_equal(m.rgb, want)
        assert m.rgb.shape == (120, 160, 3)
