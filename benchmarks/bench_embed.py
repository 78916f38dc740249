"""Embedding throughput: our batched pipeline vs the raw forward pass vs an image-at-a-time loop.

For each backbone (efficientnet-lite0 with its packaged weights, resnet50 with random weights,
which cost the same to run) and batch size (1 and 16), on 480x640 RGB uint8 camera-like images:

- ``pipeline``: ``backbone.embed(images)`` — resize (cv2 INTER_AREA) + uint8 stacking +
  normalisation on the torch side + forward in ``inference_mode``, everything we do per batch;
- ``raw``: ``backbone.forward_tensor(x)`` on a ready, normalised tensor of the same batch size
  (the floor: no preprocessing at all);
- ``loop``: the thesis way — one image at a time: resize, float conversion and normalisation
  in numpy, ``unsqueeze(0)``, forward of the plain network (``optimize=False``: BatchNorm not
  folded, default NCHW layout) under ``torch.no_grad()``.

Goals: pipeline >= 0.8x raw at the same batch size; pipeline (batch 16) >= 1.5x the loop.
Prints images/s and ends with ``RESULT`` lines; the first is efficientnet-lite0 batch 16,
pipeline vs raw forward.

    python benchmarks/bench_embed.py [--quick] [--device auto|cpu|cuda]

``VPRTOOL_BENCH_SMOKE=1`` shrinks it to batch 2 and one repetition (code paths only).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path

import cv2
import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from _common import machine_line, result_line, smoke  # noqa: E402

from vprtool.models import BACKBONES, load_backbone  # noqa: E402
from vprtool.models.embed import resize_batch  # noqa: E402


def _images(n: int, rng: np.random.Generator, h: int = 480, w: int = 640) -> list[np.ndarray]:
    out = []
    for _ in range(n):
        small = rng.integers(0, 256, (h // 16, w // 16, 3), dtype=np.uint8)
        out.append(cv2.resize(small, (w, h), interpolation=cv2.INTER_LINEAR))
    return out


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize()


def _rates(
    fns: dict[str, tuple[Callable[[], object], int]], reps: int, device: torch.device
) -> dict[str, float]:
    """Images/s of each ``fn`` (which handles ``n`` images): best of ``reps`` after a warm-up.

    The variants are timed in turns, so that load from other processes hits them alike; the
    best run is the least disturbed one.
    """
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


def _loop_fn(plain: object, images: list[np.ndarray]) -> Callable[[], object]:
    """The thesis way: image by image, numpy preprocessing, the plain (unfolded, NCHW) network."""
    net = plain.net  # type: ignore[attr-defined]
    dev = plain.device  # type: ignore[attr-defined]
    pre = plain.preprocessing  # type: ignore[attr-defined]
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repetitions (< 1 min on 2 cores)")
    ap.add_argument("--device", default="cpu", help="auto | cpu | cuda (default cpu)")
    args = ap.parse_args()
    tiny = smoke()  # VPRTOOL_BENCH_SMOKE=1: code paths only, numbers meaningless
    quick = args.quick or tiny
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    reps = 1 if tiny else (3 if quick else 6)
    big = 2 if tiny else 16
    results: list[str] = []
    table: list[tuple[str, int, float, float, float]] = []
    for name, weights in (("efficientnet-lite0", None), ("resnet50", "random")):
        bb = load_backbone(name, weights=weights, device=args.device)
        plain = BACKBONES[name](weights=weights, device=args.device, optimize=False)
        dev = bb.device  # type: ignore[attr-defined]
        for bs in (big, 1):
            # The loop always goes image by image; it is timed on as many images as the batch
            # (a few when bs = 1).
            n_loop = bs if bs > 1 else (1 if tiny else 2 if quick else 8)
            images = _images(max(bs, n_loop), rng)
            batch = images[:bs]
            x = bb.to_tensor(resize_batch(batch, bb.input_size))  # type: ignore[attr-defined]
            rates = _rates(
                {
                    "pipe": (partial(bb.embed, batch), bs),
                    "raw": (partial(bb.forward_tensor, x), bs),  # type: ignore[attr-defined]
                    "loop": (_loop_fn(plain, images[:n_loop]), n_loop),
                },
                1 if quick and name == "resnet50" else reps,
                dev,
            )
            r_pipe, r_raw, r_loop = rates["pipe"], rates["raw"], rates["loop"]
            table.append((name, bs, r_pipe, r_raw, r_loop))
            for what, base in (("raw", r_raw), ("loop", r_loop)):
                results.append(
                    result_line(
                        f"{name}_b{bs}_pipeline_vs_{what}", r_pipe, base, "img/s", higher_is_better=True
                    )
                )
        del bb, plain
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(machine_line())
    print(
        f"device {args.device}; input 480x640 RGB uint8; load average {load:.2f} (other processes share the CPUs)"
    )
    print(f"{'backbone':<20}{'batch':>6}{'pipeline':>12}{'raw fwd':>12}{'loop (b=1)':>12}  img/s")
    for name, bs, p, rr, lo in table:
        print(f"{name:<20}{bs:>6}{p:>12.2f}{rr:>12.2f}{lo:>12.2f}")
    for line in results:
        print(line)


if __name__ == "__main__":
    main()
