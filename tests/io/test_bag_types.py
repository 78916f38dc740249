"""Image encodings, LaserScan variants as drivers write them, and quiet codec errors."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from vprtool.core.types import Image, LaserScan
from vprtool.io import bag_types as bt
from vprtool.io.bags import BagWriter, open_bag
from vprtool.io.quiet import captured_stderr

S = 1_000_000_000
T0 = 1_700_000_000 * S


def _picture() -> np.ndarray:
    yy, xx = np.mgrid[0:24, 0:32]
    return np.stack([(xx * 8) % 256, (yy * 10) % 256, np.full_like(xx, 77)], axis=-1).astype(np.uint8)


def _write_raw(
    tmp_path: Path, encoding: str, data: np.ndarray, h: int, w: int, step: int, big: int = 0
) -> Image:
    path = tmp_path / "raw"
    with BagWriter(path, "mcap") as bag:
        msg = bag.ros.raw_image_bytes("/cam", T0, "camera", data, h, w, encoding, step)
        msg.is_bigendian = big
        bag.write_message("/cam", bt.IMAGE, T0, msg)
    with open_bag(path) as bag:
        (_, _, img), *_ = list(bag.messages("/cam"))
    assert isinstance(img, Image)
    return img


@pytest.mark.parametrize(
    ("encoding", "convert"),
    [
        ("rgb8", lambda rgb: rgb),
        ("bgr8", lambda rgb: rgb[:, :, ::-1]),
        ("rgba8", lambda rgb: np.dstack([rgb, np.full(rgb.shape[:2], 9, np.uint8)])),
        ("bgra8", lambda rgb: np.dstack([rgb[:, :, ::-1], np.full(rgb.shape[:2], 9, np.uint8)])),
    ],
)
def test_colour_encodings_give_the_same_rgb(tmp_path: Path, encoding: str, convert: object) -> None:
    rgb = _picture()
    px = np.ascontiguousarray(convert(rgb))  # type: ignore[operator]
    h, w, ch = px.shape
    # rows padded to a stride larger than the pixels, as some drivers do
    step = w * ch + 4
    rows = np.zeros((h, step), np.uint8)
    rows[:, : w * ch] = px.reshape(h, -1)
    img = _write_raw(tmp_path, encoding, rows.reshape(-1), h, w, step)
    assert img.format == encoding
    np.testing.assert_array_equal(img.rgb, rgb)


def test_mono8_and_mono16(tmp_path: Path) -> None:
    grey = (np.arange(24 * 32).reshape(24, 32) % 256).astype(np.uint8)
    img = _write_raw(tmp_path, "mono8", grey.reshape(-1), 24, 32, 32)
    assert img.rgb is not None
    np.testing.assert_array_equal(img.rgb[:, :, 1], grey)
    g16 = grey.astype(np.uint16) * 256 + 200  # the low byte must not matter
    for big, order in ((0, "<u2"), (1, ">u2")):
        data = np.frombuffer(g16.astype(order).tobytes(), np.uint8)
        img16 = _write_raw(tmp_path / f"m16-{big}", "mono16", data, 24, 32, 64, big)
        assert img16.rgb is not None
        np.testing.assert_array_equal(img16.rgb[:, :, 0], grey)


def _mosaic(rgb: np.ndarray, pattern: str) -> np.ndarray:
    """A Bayer mosaic of ``rgb`` with ``pattern`` naming the colours of the top-left 2x2 block."""
    idx = {"r": 0, "g": 1, "b": 2}
    out = np.zeros(rgb.shape[:2], np.uint8)
    for k, (dy, dx) in enumerate(((0, 0), (0, 1), (1, 0), (1, 1))):
        out[dy::2, dx::2] = rgb[dy::2, dx::2, idx[pattern[k]]]
    return out


@pytest.mark.parametrize("pattern", ["rggb", "bggr", "gbrg", "grbg"])
def test_bayer_patterns_demosaic_to_the_right_colour(tmp_path: Path, pattern: str) -> None:
    # A flat colour survives demosaicing exactly (away from the border): a wrong pattern
    # code swaps red and blue or mixes green in.
    rgb = np.zeros((16, 16, 3), np.uint8)
    rgb[:] = (200, 120, 40)
    img = _write_raw(tmp_path, f"bayer_{pattern}8", _mosaic(rgb, pattern).reshape(-1), 16, 16, 16)
    assert img.rgb is not None
    np.testing.assert_allclose(img.rgb[4:-4, 4:-4].reshape(-1, 3).mean(axis=0), (200, 120, 40), atol=2)


@pytest.mark.parametrize("encoding", ["yuv422", "uyvy", "yuyv", "yuv422_yuy2"])
def test_packed_yuv(tmp_path: Path, encoding: str) -> None:
    # BT.601 video range, what cameras send and what OpenCV's 4:2:2 conversions expect
    r, g, b = 30, 160, 220
    full = np.ones((8, 16))
    y = np.round(full * (16 + 0.257 * r + 0.504 * g + 0.098 * b)).astype(np.uint8)
    u = np.round(full * (128 - 0.148 * r - 0.291 * g + 0.439 * b)).astype(np.uint8)
    v = np.round(full * (128 + 0.439 * r - 0.368 * g - 0.071 * b)).astype(np.uint8)
    packed = np.zeros((8, 32), np.uint8)
    if encoding in ("yuv422", "uyvy"):
        packed[:, 0::4], packed[:, 1::4], packed[:, 2::4], packed[:, 3::4] = (
            u[:, 0::2],
            y[:, 0::2],
            v[:, 0::2],
            y[:, 1::2],
        )
    else:
        packed[:, 0::4], packed[:, 1::4], packed[:, 2::4], packed[:, 3::4] = (
            y[:, 0::2],
            u[:, 0::2],
            y[:, 1::2],
            v[:, 0::2],
        )
    img = _write_raw(tmp_path, encoding, packed.reshape(-1), 8, 16, 32)
    assert img.rgb is not None
    np.testing.assert_allclose(img.rgb.reshape(-1, 3).mean(axis=0), (30, 160, 220), atol=4)


def test_unknown_encoding_and_short_buffer(tmp_path: Path) -> None:
    from vprtool.errors import BagError

    with pytest.raises(BagError, match="32FC1.*not supported"):
        _write_raw(tmp_path / "a", "32FC1", np.zeros(16, np.uint8), 2, 2, 8)
    img = _write_raw(tmp_path / "b", "bayer_rggb8", np.zeros(10, np.uint8), 4, 4, 4)
    assert img.rgb is None and img.format == bt.CORRUPT


@pytest.mark.parametrize("fmt", ["jpeg", "png"])
def test_compressed_jpeg_and_png(fmt: str) -> None:
    rgb = _picture()
    ok, buf = cv2.imencode(".jpg" if fmt == "jpeg" else ".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    assert ok
    img = bt.decode_compressed(buf.tobytes(), T0, "camera", f"rgb8; {fmt} compressed bgr8")
    assert img.format == fmt and img.rgb is not None
    if fmt == "png":
        np.testing.assert_array_equal(img.rgb, rgb)
    else:
        assert float(np.abs(img.rgb.astype(int) - rgb).mean()) < 6


def test_corrupt_jpeg_is_counted_and_codec_text_kept_off_stderr(tmp_path: Path) -> None:
    # In a child process so that the check sees the real fd 2, not pytest's capture. This
    # OpenCV build's libjpeg may or may not print; a C-level write inside the same guard
    # stands in for it (libjpeg's "Corrupt JPEG data" goes through fprintf(stderr)).
    rgb = _picture()
    ok, buf = cv2.imencode(".jpg", rgb)
    data = buf.tobytes()
    (tmp_path / "a.jpg").write_bytes(data[:-2] + b"\x00\x11\x22\xff\xd9")  # extraneous bytes
    (tmp_path / "b.jpg").write_bytes(data[: len(data) // 2])  # truncated
    code = (
        "import os; from vprtool.io import bag_types as bt\n"
        f"imgs = [bt.decode_compressed(open(r'{tmp_path}/' + n + '.jpg', 'rb').read(), 1, 'c') for n in 'ab']\n"
        "with bt.DECODER_NOISE.quiet():\n"
        "    os.write(2, b'Corrupt JPEG data: 3 extraneous bytes before marker 0xd9\\n')\n"
        "print([i.format for i in imgs], bt.DECODER_NOISE.lines >= 1, bt.DECODER_NOISE.summary())\n"
    )
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])}
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=60)
    assert res.returncode == 0, res.stderr
    assert res.stderr == ""
    assert res.stdout.startswith("['jpeg', 'corrupt'] True")
    assert "decoder message" in res.stdout


def test_captured_stderr_catches_c_level_writes() -> None:
    with captured_stderr() as cap:
        os.write(2, b"Corrupt JPEG data: 3 extraneous bytes\n")
    assert cap.lines == ["Corrupt JPEG data: 3 extraneous bytes"]


# --------------------------------------------------------------------------- laser scans


def _scan(
    ranges: np.ndarray, amin: float, inc: float, rmin: float = 0.1, rmax: float = 10.0, **kw: float
) -> LaserScan:
    return LaserScan(T0, "laser", amin, inc, rmin, rmax, np.asarray(ranges, np.float32), None, **kw)


def test_no_return_values_become_nan() -> None:
    r = np.array([1.0, np.nan, np.inf, -np.inf, 0.0, 0.05, 10.5, 9.99, 0.1], np.float32)
    out = bt.scan_ranges(_scan(r, -1.0, 0.1))
    assert np.isnan(out[1:7]).all()
    np.testing.assert_allclose(out[[0, 7, 8]], [1.0, 9.99, 0.1], rtol=1e-6)
    # a driver that leaves range_max 0 keeps its long returns
    assert bt.scan_ranges(_scan(np.array([25.0], np.float32), 0.0, 0.1, 0.0, 0.0))[0] == 25.0


@pytest.mark.parametrize("beams", [360, 720, 1081])
def test_beam_counts_and_asymmetric_or_reversed_fields(beams: int) -> None:
    # A 1081-beam Hokuyo covers 270 deg; RPLidars 360 deg; fields need not be centred.
    fov = math.radians(270.0) if beams == 1081 else 2 * math.pi * (beams - 1) / beams
    inc = fov / (beams - 1)
    a = bt.scan_angles(_scan(np.ones(beams), -0.5, inc))
    assert a.size == beams
    assert a[0] == pytest.approx(-0.5) and a[-1] == pytest.approx(-0.5 + fov)
    rev = bt.scan_angles(_scan(np.ones(beams), 2.0, -inc))
    assert rev[-1] == pytest.approx(2.0 - fov) and np.all(np.diff(rev) < 0)


def test_missing_timing_comes_from_the_stamps() -> None:
    n = 360
    inc = 2 * math.pi / n
    period = 0.125  # 8 Hz
    stream = [(T0 + int(k * period * S), _scan(np.ones(n), -math.pi, inc)) for k in range(4)]
    for s in stream[1:]:
        s[1].t_ns = s[0]
    stream[0][1].t_ns = stream[0][0]
    out = list(bt.fill_scan_timing(stream))
    assert [t for t, _ in out] == [t for t, _ in stream]
    for _, s in out:
        assert s.scan_time == pytest.approx(period)
        assert s.time_increment == pytest.approx(period / n)
    # a scan that has its timing keeps it; scan_time alone gives the per-beam time
    given = _scan(np.ones(n), 0.0, inc, scan_time=0.2, time_increment=1e-4)
    assert bt.scan_period_s(given, 0.125) == (0.2, 1e-4)
    assert bt.scan_period_s(_scan(np.ones(n), 0.0, -inc, scan_time=0.2), None)[1] == pytest.approx(0.2 / n)
    assert bt.scan_period_s(_scan(np.ones(n), 0.0, inc), None) == (0.0, 0.0)
