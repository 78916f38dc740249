"""Bag streaming benchmark: write a large bag of scans + images, read it back, watch memory.

The headline goal is that reading streams: peak memory must stay far below the bag size
(loading every message into a list costs at least the bag size). Each read runs in a fresh
subprocess so its peak RSS (``ru_maxrss``) is its own; a sampling thread records how RSS
grows over time as a second check.

    python benchmarks/bench_bag.py            # ~1 GB MCAP bag
    python benchmarks/bench_bag.py --quick    # ~50 MB
    VPRTOOL_BENCH_SMOKE=1 python benchmarks/bench_bag.py --quick   # ~4 MB (smoke test)

RESULT lines (first = headline):
    bag_read_peak_rss   ours = peak RSS of messages() over the whole bag, baseline = bag size
    bag_read_throughput ours = messages() MB/s (typed, images converted), baseline = plain
                        rosbags AnyReader iteration over the same messages (raw bytes, no
                        deserialisation): the price of typed decoding
    bag_write_throughput ours = BagWriter MB/s, baseline = rosbags Writer given
                        pre-serialised bytes (storage cost only)
"""

from __future__ import annotations

import argparse
import json
import math
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from _common import smoke  # noqa: E402

from vprtool.core.types import Image, LaserScan  # noqa: E402
from vprtool.io.bags import BagWriter, open_bag  # noqa: E402

S = 1_000_000_000
T0 = 1_700_000_000 * S
H, W = 480, 640
SCANS_PER_IMAGE = 4  # 40 Hz lidar, 10 Hz camera
BEAMS = 720


def rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux


def bag_bytes(path: Path) -> int:
    if path.is_file():
        return path.stat().st_size
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def frames(n_images: int, seed: int):
    """Yield the messages in time order: (kind, obj)."""
    rng = np.random.default_rng(seed)
    # A few distinct images reused: generation must not dominate the timing.
    pool = [rng.integers(0, 256, size=(H, W, 3), dtype=np.uint8) for _ in range(4)]
    ranges = rng.uniform(0.2, 12.0, size=(8, BEAMS)).astype(np.float32)
    k = 0
    for i in range(n_images):
        for j in range(SCANS_PER_IMAGE):
            t = T0 + k * (S // 40)
            k += 1
            yield "scan", LaserScan(t, "laser", -math.pi, 2 * math.pi / BEAMS, 0.1, 12.0, ranges[k % 8])
            if j == 0:
                yield "image", Image(t, "camera", pool[i % 4])


def write_ours(path: Path, fmt: str, n_images: int) -> float:
    t = time.perf_counter()
    with BagWriter(path, fmt) as w:
        for kind, obj in frames(n_images, 0):
            if kind == "scan":
                w.write_scan("/scan", obj)
            else:
                w.write_image("/camera/image_raw", obj, compressed=False)
    return time.perf_counter() - t


def write_baseline(path: Path, fmt: str, n_images: int) -> float:
    """rosbags Writer fed bytes serialised once up front: the storage layer alone."""
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Writer2

    # Serialise one scan and one image of each kind with our builder, outside the timing.
    tmp = Path(tempfile.mkdtemp(dir=path.parent))
    proto = BagWriter(tmp / "x", fmt)
    ser = proto.typestore.serialize_ros1 if fmt == "ros1" else proto.typestore.serialize_cdr
    samples = {}
    for kind, obj in frames(4, 0):
        if kind == "scan" and "scan" not in samples:
            samples["scan"] = bytes(ser(proto.ros.scan("/scan", obj), "sensor_msgs/msg/LaserScan"))
        if kind == "image" and "image" not in samples:
            samples["image"] = bytes(ser(proto.ros.raw_image("/i", obj, obj.rgb), "sensor_msgs/msg/Image"))
    shutil.rmtree(tmp)
    t = time.perf_counter()
    if fmt == "ros1":
        w = Writer1(path)
    else:
        plugin = StoragePlugin.MCAP if fmt == "mcap" else StoragePlugin.SQLITE3
        w = Writer2(path, version=8, storage_plugin=plugin)
    with w:
        cs = w.add_connection("/scan", "sensor_msgs/msg/LaserScan", typestore=proto.typestore)
        ci = w.add_connection("/camera/image_raw", "sensor_msgs/msg/Image", typestore=proto.typestore)
        k = 0
        for _ in range(n_images):
            for j in range(SCANS_PER_IMAGE):
                ts = T0 + k * (S // 40)
                k += 1
                w.write(cs, ts, samples["scan"])
                if j == 0:
                    w.write(ci, ts, samples["image"])
    return time.perf_counter() - t


def read_child(path: str, mode: str) -> None:
    """Run in a subprocess: stream the bag and print timing and memory as JSON."""
    base = rss_mb()
    samples: list[float] = []
    stop = threading.Event()

    def sample() -> None:
        while not stop.is_set():
            samples.append(rss_mb())
            time.sleep(0.05)

    th = threading.Thread(target=sample, daemon=True)
    th.start()
    t = time.perf_counter()
    n = 0
    checksum = 0.0
    if mode == "ours":
        with open_bag(path) as bag:
            for _topic, _t, msg in bag.messages(["/scan", "/camera/image_raw"]):
                n += 1
                # Touch the data so nothing is skipped lazily.
                checksum += float(msg.ranges[0]) if isinstance(msg, LaserScan) else float(msg.rgb[0, 0, 0])
    else:
        from rosbags.highlevel import AnyReader

        with AnyReader([Path(path)]) as r:
            for _conn, _t, raw in r.messages():
                n += 1
                checksum += raw[-1]
    dt = time.perf_counter() - t
    stop.set()
    th.join()
    print(
        json.dumps(
            {
                "n": n,
                "seconds": dt,
                "peak_rss_mb": peak_rss_mb(),
                "start_rss_mb": base,
                "rss_first_quarter_mb": max(samples[: max(1, len(samples) // 4)]),
                "rss_last_quarter_mb": max(samples[-max(1, len(samples) // 4) :]),
                "checksum": checksum,
            }
        )
    )


def run_child(path: Path, mode: str) -> dict:
    out = subprocess.run(
        [sys.executable, __file__, "--read-child", str(path), "--mode", mode],
        check=True,
        capture_output=True,
        text=True,
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="~50 MB instead of ~1 GB")
    ap.add_argument("--size-mb", type=float, default=None, help="target bag size (MB)")
    ap.add_argument("--fmt", default="mcap", choices=["mcap", "sqlite3", "ros1"])
    ap.add_argument("--dir", default=None, help="where to write the temporary bags")
    ap.add_argument("--read-child", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--mode", default="ours", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.read_child:
        read_child(args.read_child, args.mode)
        return

    # VPRTOOL_BENCH_SMOKE (tests/test_benchmarks.py): a few MB, just to run every code path.
    size_mb = args.size_mb or (4.0 if smoke() else 50.0 if args.quick else 1100.0)
    per_image = H * W * 3 + SCANS_PER_IMAGE * BEAMS * 4 + 500
    n_images = max(1, int(size_mb * 2**20 / per_image))
    work = Path(tempfile.mkdtemp(prefix="vprtool-bench-bag-", dir=args.dir))
    suffix = ".bag" if args.fmt == "ros1" else ""
    ours_path, base_path = work / f"ours{suffix}", work / f"base{suffix}"
    try:
        t_ours = write_ours(ours_path, args.fmt, n_images)
        size = bag_bytes(ours_path) / 2**20
        t_base = write_baseline(base_path, args.fmt, n_images)
        size_base = bag_bytes(base_path) / 2**20
        shutil.rmtree(base_path) if base_path.is_dir() else base_path.unlink()
        print(
            f"bag: {args.fmt}, {n_images} images {W}x{H} rgb8 + {n_images * SCANS_PER_IMAGE} scans, {size:.0f} MB"
        )
        print(
            f"write: ours {t_ours:.1f} s ({size / t_ours:.0f} MB/s), rosbags pre-serialised {t_base:.1f} s ({size_base / t_base:.0f} MB/s)"
        )

        ours = run_child(ours_path, "ours")
        raw = run_child(ours_path, "raw")
        n_msgs = n_images * (SCANS_PER_IMAGE + 1)
        assert ours["n"] == n_msgs and raw["n"] == n_msgs, (ours["n"], raw["n"], n_msgs)
        print(
            f"read (messages): {ours['seconds']:.1f} s, {size / ours['seconds']:.0f} MB/s, "
            f"peak RSS {ours['peak_rss_mb']:.0f} MB (process start {ours['start_rss_mb']:.0f} MB; "
            f"max RSS first quarter {ours['rss_first_quarter_mb']:.0f} MB, last quarter "
            f"{ours['rss_last_quarter_mb']:.0f} MB)"
        )
        print(
            f"read (rosbags raw bytes): {raw['seconds']:.1f} s, {size / raw['seconds']:.0f} MB/s, "
            f"peak RSS {raw['peak_rss_mb']:.0f} MB"
        )
        print(
            f"RESULT bag_read_peak_rss ours={ours['peak_rss_mb']:.0f}MB baseline={size:.0f}MB ratio={ours['peak_rss_mb'] / size:.3f}"
        )
        r_ours, r_raw = size / ours["seconds"], size / raw["seconds"]
        print(
            f"RESULT bag_read_throughput ours={r_ours:.0f}MB/s baseline={r_raw:.0f}MB/s ratio={r_ours / r_raw:.2f}"
        )
        w_ours, w_base = size / t_ours, size_base / t_base
        print(
            f"RESULT bag_write_throughput ours={w_ours:.0f}MB/s baseline={w_base:.0f}MB/s ratio={w_ours / w_base:.2f}"
        )
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
