"""``vprtool demo``: the whole chain on the bundled samples, offline.

data-samples/lab (or a fresh simulation) → build-db (EfficientNet-Lite0) → relocalize every
trial in vpr and global mode → evaluate (Table 5.1 + vpr-vs-global comparison).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vprtool.config import Config
from vprtool.core.types import Progress
from vprtool.errors import RunError

SAMPLES = Path(__file__).resolve().parent.parent.parent / "data-samples" / "lab"


@dataclass
class DemoResult:
    out_dir: Path
    manifest: Path
    db_dir: Path
    run_dirs: dict[str, Path]
    report_dir: Path
    evaluation: Any
    timings: dict[str, float] = field(default_factory=dict)
    map_yaml: Path | None = None
    spin_coverage: float | None = None  # share of the free space a spin finds views for (core/coverage)

    def closing_lines(self) -> list[str]:
        """What the demo tells the user at the end: how it went, where ``report.md`` is and
        what is in it."""
        from vprtool.core.metrics import mode_label

        runs = list(self.evaluation.metrics)
        per_mode = []
        for mode in dict.fromkeys(r.mode for r in runs):
            sel = [r for r in runs if r.mode == mode]
            per_mode.append(f"{mode_label(mode)} {sum(r.success for r in sel)} of {len(sel)} runs succeeded")
        total = sum(self.timings.values())
        report = self.report_dir / "report.md"
        return [
            f"demo done in {total:.0f} s: " + "; ".join(per_mode) + ".",
            f"open {report}: Table 5.1 (errors of the VPR seed and of the filter, static and dynamic), "
            "the VPR vs global comparison (success, time to converge split into the query spin and the "
            "filter, final error) and one error-over-time plot per kidnap position, each with a sentence "
            "on how to read it.",
            f"database: {self.db_dir}"
            + (
                ""
                if self.spin_coverage is None
                else f" (spin coverage {100 * self.spin_coverage:.0f} % of the free space: "
                f"vprtool db plot {self.db_dir} --map {self.map_yaml} --coverage shows where)"
            )
            + "; each run's matches, clusters and particle figures: "
            + ", ".join(f"{p}/<trial>/" for p in self.run_dirs.values()),
        ]


def run_demo(
    out_dir: Path,
    cfg: Config,
    samples: Path | None = None,
    simulate_trials: int | None = None,
    progress: Progress | None = None,
) -> DemoResult:
    """Run the chain into ``out_dir``; simulate a lab set when ``samples`` has no manifest.json.

    ``simulate_trials`` forces a fresh simulation with that many trials (used by the CI
    smoke test to keep it short).
    """
    from vprtool.pipeline.build_db import build_db
    from vprtool.pipeline.evaluate import evaluate
    from vprtool.pipeline.relocalize import relocalize

    out_dir = Path(out_dir)
    src = Path(samples) if samples is not None else SAMPLES
    manifest = src / "manifest.json"
    if samples is not None and simulate_trials is None and not manifest.is_file():
        # An explicit --samples that is not simulator output is a mistake, not a cue to simulate.
        raise RunError(
            f"--samples {src} holds no manifest.json; give a folder written by vprtool sim, "
            "or leave --samples out"
        )
    out_dir.mkdir(parents=True, exist_ok=True)
    timings: dict[str, float] = {}
    if simulate_trials is not None or not manifest.exists():
        from vprtool.pipeline.sim import simulate

        t0 = time.perf_counter()
        sim_dir = out_dir / "sim"
        sc = cfg.sim
        if simulate_trials is not None:
            sc.trials = simulate_trials
        if not (sim_dir / "manifest.json").exists():
            simulate(sim_dir, sc, cfg.seed, progress=progress)
        manifest = sim_dir / "manifest.json"
        timings["sim_s"] = time.perf_counter() - t0
    try:
        m = json.loads(manifest.read_text())
        map_yaml = manifest.parent / m["map"]
        mapping_bag = manifest.parent / m["mapping"]["bag"]
    except (OSError, json.JSONDecodeError, KeyError, TypeError) as e:
        raise RunError(f"{manifest} is not a usable simulator manifest: {e}") from None

    t0 = time.perf_counter()
    db_dir = out_dir / "db"
    build_db(mapping_bag, db_dir, cfg, force=True, progress=progress)
    timings["build_db_s"] = time.perf_counter() - t0
    from vprtool.pipeline.check import database_on_map

    spin_coverage = database_on_map(db_dir, map_yaml, cfg)[2].ready

    run_dirs: dict[str, Path] = {}
    for mode in ("vpr", "global"):
        t0 = time.perf_counter()
        run_dirs[mode] = out_dir / f"runs-{mode}"
        relocalize(
            [manifest],
            map_yaml=map_yaml,
            out_dir=run_dirs[mode],
            db_dir=db_dir if mode == "vpr" else None,
            mode=mode,
            cfg=cfg,
            progress=progress,
            force=True,
        )
        timings[f"relocalize_{mode}_s"] = time.perf_counter() - t0

    t0 = time.perf_counter()
    report_dir = out_dir / "report"
    evaluation = evaluate(
        list(run_dirs.values()),
        manifest,
        report_dir,
        cfg.eval,
        full_config=cfg,
        progress=progress,
        force=True,
    )
    timings["evaluate_s"] = time.perf_counter() - t0
    return DemoResult(
        out_dir, manifest, db_dir, run_dirs, report_dir, evaluation, timings, map_yaml, spin_coverage
    )
