"""Embedding throughput per runtime: the compiled runtimes (ONNX Runtime, OpenVINO) vs torch eager.

For each backbone (efficientnet-lite0 with its packaged weights, the product's default; resnet50
with random weights, which cost the same to run) and batch size (16 and 1), on 480x640 RGB uint8
camera-like images, ``backbone.embed(images)`` — everything the product does per batch: resize
(cv2 INTER_AREA), uint8 stacking, normalisation and the forward pass — timed for every runtime
``model.runtime`` offers (``torch``: eager, BatchNorm folded, channels-last; ``onnx``;
``openvino`` when installed). The runtimes are timed in turns, in one process, so load from
other processes hits them alike; each figure is the best of the repetitions (the least
disturbed). Every runtime's descriptors are checked against torch's (cosine per image).
The thesis way (one image at a time, numpy preprocessing, the plain unfolded network) is
timed too, as a floor for what the batching gives.

Threads: torch uses ``torch.get_num_threads()`` (``--threads`` sets it), the compiled runtimes
the same number of intra-op threads and one inter-op thread; the RESULT lines say how many.

    python benchmarks/bench_embed.py [--quick] [--device cpu|cuda] [--threads N]

RESULT lines (first = headline):
    embed_b16    ours = fastest compiled runtime, baseline = torch eager, img/s at batch 16
    embed_b1     the same at batch 1
    embed_<runtime>_b<n>, resnet50_..._b<n>, ..._vs_loop   the others

``VPRTOOL_BENCH_SMOKE=1`` shrinks it to efficientnet-lite0, torch vs onnx, batch 2 and one
repetition (code paths only).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import machine_line, result_line, smoke  # noqa: E402

from vprtool.models import BACKBONES, RUNTIMES, load_backbone  # noqa: E402


def _images(n: int, rng: np.random.Generator, h: int = 480, w: int = 640) -> list[np.ndarray]:
    out = []
    for _ in range(n):
        small = rng.integers(0, 256, (h // 16, w // 16, 3), dtype=np.uint8)
        out.append(cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR))
    return out


def _sync(device: str) -> None:
    if device.startswith("cuda"):
        torch.cuda.synchronize()


def _rates(fns: dict[str, tuple[Callable[[], object], int]], reps: int, device: str) -> dict[str, float]:
    """Images/s of each ``fn`` (which handles ``n`` images): best of ``reps`` after a warm-up,
    the variants timed in turns."""
    best = dict.fromkeys(fns, float("inf"))
    for fn, _ in fns.values():
        fn()
    _sync(device)
    for _ in range(reps):
        for key, (fn, _) in fns.items():
            t0 = time.perf_counter()
            fn()
            _sync(device)
            best[key] = min(best[key], time.perf_counter() - t0)
    return {k: fns[k][1] / best[k] for k in fns}


def _loop_fn(plain: Any, images: list[np.ndarray]) -> Callable[[], object]:
    """The thesis way: image by image, numpy preprocessing, the plain (unfolded, NCHW) network."""
    net, dev, pre = plain.net, plain.device, plain.preprocessing
    h, w = pre.input_size
    mean = np.asarray(pre.mean, np.float32)
    std = np.asarray(pre.std, np.float32)

    def run() -> list[np.ndarray]:
        out = []
        with torch.no_grad():
            for im in images:
                x = (cv2.resize(im, (w, h), interpolation=cv2.INTER_AREA).astype(np.float32) - mean) / std
                t = torch.from_numpy(x.transpose(2, 0, 1).copy()).unsqueeze(0).to(dev)
                out.append(net(t).cpu().numpy()[0])
        return out

    return run


def _available_runtimes(device: str) -> list[str]:
    """The runtimes that can run here (compiled ones: CPU only; openvino: when installed)."""
    out = ["torch"]
    if device.startswith("cuda"):
        return out
    for rt in RUNTIMES[1:]:
        mod = {"onnx": "onnxruntime", "openvino": "openvino"}[rt]
        try:
            __import__(mod)
        except ImportError:
            print(f"note: {rt} runtime skipped ({mod} is not installed)")
            continue
        out.append(rt)
    return out


def _cos_min(a: np.ndarray, b: np.ndarray) -> float:
    c = (a * b).sum(1) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))
    return float(c.min())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repetitions (about a minute on 2 cores)")
    ap.add_argument(
        "--device", default="cpu", help="cpu | cuda (default cpu; compiled runtimes are CPU only)"
    )
    ap.add_argument("--threads", type=int, default=None, help="torch / runtime threads (default: torch's)")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    threads = torch.get_num_threads()
    tiny = smoke()  # VPRTOOL_BENCH_SMOKE=1: code paths only, numbers meaningless
    quick = args.quick or tiny
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    reps = 1 if tiny else (5 if quick else 10)
    big = 2 if tiny else 16
    runtimes = _available_runtimes(args.device)
    head: list[str] = []
    results: list[str] = []
    table: list[tuple[str, int, dict[str, float]]] = []
    # The smoke run: efficientnet-lite0, torch vs onnx only (every export costs seconds).
    models = (
        (("efficientnet-lite0", None),) if tiny else (("efficientnet-lite0", None), ("resnet50", "random"))
    )
    for name, weights in models:
        # ResNet-50 is 10x the work: under --quick only torch vs onnx, once, without the loop.
        rts = runtimes[:2] if (quick and name == "resnet50") or tiny else runtimes
        with_loop = not (quick and name == "resnet50")
        bbs = {rt: load_backbone(name, weights=weights, device=args.device, runtime=rt) for rt in rts}
        plain = BACKBONES[name](weights=weights, device=args.device, optimize=False)
        for bs in (big, 1):
            # The loop goes image by image (its rate is per image): a few images under --quick.
            n_loop = (1 if tiny else 2) if quick else (bs if bs > 1 else 8)
            images = _images(max(bs, n_loop), rng)
            batch = images[:bs]
            ref = bbs["torch"].embed(batch)
            for rt in rts[1:]:
                c = _cos_min(ref, bbs[rt].embed(batch))
                print(f"{name} b{bs}: {rt} vs torch descriptors, min cosine {c:.7f}")
                if c < 0.9999:
                    raise SystemExit(
                        f"{name}: {rt} descriptors differ from torch's (cosine {c:.6f} < 0.9999)"
                    )
            fns: dict[str, tuple[Callable[[], object], int]] = {
                rt: (partial(bbs[rt].embed, batch), bs) for rt in rts
            }
            if with_loop:
                fns["loop"] = (_loop_fn(plain, images[:n_loop]), n_loop)
            rates = _rates(fns, 1 if quick and name == "resnet50" else reps, args.device)
            table.append((name, bs, rates))
            compiled = {rt: rates[rt] for rt in rts[1:]}
            fastest = max(compiled, key=lambda k: compiled[k]) if compiled else "torch"
            tag = "b1" if bs == 1 else "b16"  # the smoke run (batch 2) keeps the names
            if name == "efficientnet-lite0":
                head.append(
                    result_line(
                        f"embed_{tag}", rates[fastest], rates["torch"], "img/s", higher_is_better=True
                    )
                    + f" threads={threads}"
                )
                print(f"{name} b{bs}: fastest runtime {fastest}")
            for rt in rts[1:]:
                results.append(
                    result_line(
                        f"{name}_{tag}_{rt}_vs_torch",
                        rates[rt],
                        rates["torch"],
                        "img/s",
                        higher_is_better=True,
                    )
                )
            if with_loop:
                results.append(
                    result_line(
                        f"{name}_{tag}_{fastest}_vs_loop",
                        rates[fastest],
                        rates["loop"],
                        "img/s",
                        higher_is_better=True,
                    )
                )
        del bbs, plain
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(machine_line())
    print(
        f"device {args.device}; input 480x640 RGB uint8; {threads} torch/runtime threads; load average "
        f"{load:.2f} (other processes share the CPUs)"
    )
    cols = runtimes + ["loop"]
    print(f"{'backbone':<20}{'batch':>6}" + "".join(f"{c:>12}" for c in cols) + "  img/s")
    for name, bs, rates in table:
        print(f"{name:<20}{bs:>6}" + "".join(f"{rates.get(c, float('nan')):>12.2f}" for c in cols))
    for line in head + results:
        print(line)


if __name__ == "__main__":
    main()
