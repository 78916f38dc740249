"""The bad-input battery: every command, one table of cases.

Each case is ``argv template → expected exit code + a fragment of the one error line``. Every
case checks the same contract (DEVELOPERS.md, issue 17):

- exit code 1 for bad input, 2 for CLI misuse;
- for exit 1, exactly one line on stderr (``error: ...``) holding the fragment; for exit 2 the
  CLI library's usage block is allowed;
- no traceback anywhere, and no C library chatter (libjpeg, OpenCV) on fd 2;
- every input named on the command line is byte-identical afterwards;
- ``--out`` is absent afterwards, or unchanged when it existed, and no hidden temporaries
  are left beside it.

The inputs are built once per session with the project's own writers (the simulator, build-db,
relocalize, BagWriter) into a temporary folder; the cases run in-process through
``vprtool.cli.main``.
"""

from __future__ import annotations

import gzip
import hashlib
import json
import os
import shutil
import signal
import stat
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from vprtool.cli import main
from vprtool.core.types import Image, LaserScan, Odometry, Transform
from vprtool.io.bags import BagWriter

T0 = 1_700_000_000_000_000_000


# --------------------------------------------------------------------------- inputs


def nan_bag(path: Path, value: float = float("nan"), x: float = 1.0, y: float = 3.5) -> Path:
    """A 10 s bag at (x, y) in the lab that spins in place; every beam of every scan is ``value``."""
    with BagWriter(path, "mcap") as w:
        w.write_tf([Transform(T0, "base_link", "laser", 0.0, 0.0, 0.0)], static=True)
        for i in range(100):
            t = T0 + i * 100_000_000
            spinning = 10 <= i < 90
            yaw = float(np.remainder(0.08 * i + np.pi, 2 * np.pi) - np.pi) if spinning else 0.0
            w.write_tf(
                [Transform(t, "map", "odom", 0.0, 0.0, 0.0), Transform(t, "odom", "base_link", x, y, yaw)]
            )
            w.write_odometry(
                "/odom", Odometry(t, "odom", "base_link", x, y, yaw, wz=0.8 if spinning else 0.0)
            )
            ranges = np.full(360, value, np.float32)
            w.write_scan("/scan", LaserScan(t, "laser", -np.pi, 2 * np.pi / 360, 0.1, 10.0, ranges))
    return path


def carmen_log(path: Path, n: int = 60) -> Path:
    """A small valid CARMEN log: a robot driving a straight line past two walls."""
    lines = ["PARAM robot_front_laser_max 40.0 0 host 0"]
    for i in range(n):
        x, t = 0.1 * i, 100.0 + 0.2 * i
        beams = " ".join(f"{2.0 + 0.01 * ((i + k) % 7):.2f}" for k in range(181))
        lines.append(f"FLASER 181 {beams} {x:.2f} 0.0 0.0 {x:.2f} 0.0 0.0 {t:.2f} host {t:.2f}")
    path.write_text("\n".join(lines) + "\n")
    return path


def corrupt_jpeg_bag(path: Path) -> Path:
    """A mapping bag whose every camera image is a JPEG cut after its first bytes (libjpeg
    complains on fd 2 for each and decodes none)."""
    import cv2

    rng = np.random.default_rng(3)
    ok, buf = cv2.imencode(".jpg", rng.integers(0, 255, (48, 64, 3), dtype=np.uint8))
    assert ok
    cut = buf.tobytes()[: len(buf) // 4]
    with BagWriter(path, "mcap") as w:
        for i in range(8):
            t = T0 + i * 200_000_000
            w.write_tf(
                [Transform(t, "map", "odom", 0.0, 0.0, 0.0), Transform(t, "odom", "base_link", 0.3 * i, 0, 0)]
            )
            w.write_image("/cam", Image(t, "cam", None, "jpeg", cut))
    return path


def _fifo(path: Path) -> Path:
    os.mkfifo(path)
    return path


@pytest.fixture(scope="session")
def inputs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    """Paths of every good and bad input the cases use (all built here, never modified)."""
    from vprtool.config import load_config
    from vprtool.pipeline.build_db import build_db
    from vprtool.pipeline.relocalize import relocalize
    from vprtool.pipeline.sim import simulate
    from vprtool.sim.world import RouteParams

    root = tmp_path_factory.mktemp("badinputs")
    cfg = load_config(
        "default",
        [
            "sim.trials=1",
            "sim.env=static",
            "sim.image_width=160",
            "sim.image_height=120",
            "database.min_dist=1.0",
            "database.min_yaw_deg=60",
            "filter.time_limit_s=8",
        ],
    )
    lab = root / "lab"
    simulate(lab, cfg.sim, seed=5, route=RouteParams(spacing=2.5, spin_every=1, max_waypoints=4))
    manifest = json.loads((lab / "manifest.json").read_text())
    trial = lab / manifest["trials"][0]["bag"]
    db = root / "db"
    build_db(lab / "bags" / "mapping", db, cfg)
    runs = root / "runs"
    relocalize([trial], map_yaml=lab / "map.yaml", out_dir=runs, db_dir=db, mode="vpr", cfg=cfg, plots=False)

    bad = root / "bad"
    bad.mkdir()
    p: dict[str, Path] = {
        "lab": lab,
        "manifest": lab / "manifest.json",
        "map": lab / "map.yaml",
        "mapping": lab / "bags" / "mapping",
        "trial": trial,
        "gt": lab / manifest["trials"][0]["gt"],
        "db": db,
        "runs": runs,
        "events": bad / "events.json",
    }
    mcap = next(trial.glob("*.mcap"))
    # --- generic bad files
    (bad / "empty").write_bytes(b"")
    rng = np.random.default_rng(17)
    (bad / "garbage").write_bytes(rng.integers(0, 256, 1500, dtype=np.uint8).tobytes())
    (bad / "hello.txt").write_text("hello\n")
    (bad / "emptydir").mkdir()
    p["fifo"] = _fifo(bad / "fifo")
    p.update(empty=bad / "empty", garbage=bad / "garbage", text=bad / "hello.txt", emptydir=bad / "emptydir")
    # --- bags
    half = bad / "half.mcap"
    data = mcap.read_bytes()
    half.write_bytes(data[: len(data) // 2])
    p["half_mcap"] = half
    for name, meta in (
        ("meta_garbage", (bad / "garbage").read_bytes()),
        ("meta_badyaml", b"rosbag2_bagfile_information:\n  version: [1, 2\n"),
        ("meta_text", b"hello\n"),
    ):
        d = bad / name
        shutil.copytree(trial, d)
        (d / "metadata.yaml").write_bytes(meta)
        p[name] = d
    p["nan_bag"] = nan_bag(bad / "nan.mcap")
    p["inf_bag"] = nan_bag(bad / "inf.mcap", value=float("inf"))
    p["jpeg_bag"] = corrupt_jpeg_bag(bad / "jpeg.mcap")
    # --- maps
    pgm = (lab / "map.pgm").read_bytes()
    (bad / "trunc.pgm").write_bytes(pgm[: len(pgm) // 3])
    good_yaml = (lab / "map.yaml").read_text()

    def map_yaml(name: str, text: str) -> None:
        (bad / f"{name}.yaml").write_text(text)
        p[name] = bad / f"{name}.yaml"

    shutil.copy(lab / "map.pgm", bad / "map.pgm")
    map_yaml("map_noimage", good_yaml.replace("map.pgm", "nothere.pgm"))
    map_yaml("map_trunc", good_yaml.replace("map.pgm", "trunc.pgm"))
    map_yaml("map_fifoimg", good_yaml.replace("map.pgm", "fifo"))
    map_yaml("map_res0", "image: map.pgm\nresolution: 0\norigin: [0, 0, 0]\n")
    map_yaml("map_resneg", "image: map.pgm\nresolution: -0.05\norigin: [0, 0, 0]\n")
    map_yaml("map_nores", "image: map.pgm\norigin: [0, 0, 0]\n")
    map_yaml("map_nanorigin", "image: map.pgm\nresolution: 0.05\norigin: [.nan, 0, 0]\n")
    map_yaml("map_thresh", "image: map.pgm\nresolution: 0.05\norigin: [0, 0, 0]\noccupied_thresh: 1.5\n")
    map_yaml("map_list", "- image\n- map.pgm\n")
    map_yaml("map_mode", "image: map.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nmode: sideways\n")
    # --- databases
    for name in ("db_nometa", "db_badmeta", "db_fifoposes", "db_truncdesc", "db_fewrows"):
        shutil.copytree(db, bad / name)
        p[name] = bad / name
    (bad / "db_nometa" / "meta.json").unlink()
    (bad / "db_badmeta" / "meta.json").write_bytes((bad / "garbage").read_bytes())
    (bad / "db_fifoposes" / "poses.csv").unlink()
    _fifo(bad / "db_fifoposes" / "poses.csv")
    desc = (db / "descriptors.npy").read_bytes()
    (bad / "db_truncdesc" / "descriptors.npy").write_bytes(desc[: len(desc) // 2])
    rows = (db / "poses.csv").read_text().splitlines()
    (bad / "db_fewrows" / "poses.csv").write_text("\n".join(rows[:-1]) + "\n")
    # --- runs and ground truth
    for name in ("run_badresult", "run_fifotrace"):
        shutil.copytree(runs, bad / name)
        p[name] = bad / name
    sub = next(d.name for d in runs.iterdir() if d.is_dir())
    (bad / "run_badresult" / sub / "result.json").write_text("{not json")
    (bad / "run_fifotrace" / sub / "trace.csv").unlink()
    _fifo(bad / "run_fifotrace" / sub / "trace.csv")
    (bad / "calib.yaml").write_text("vicon_to_map: [1, 2\n")
    p["calib_bad"] = bad / "calib.yaml"
    (bad / "events.json").write_text("{not json")
    (bad / "manifest_bad.json").write_text("[1, 2, 3]")
    p["manifest_bad"] = bad / "manifest_bad.json"
    (bad / "gt_bad.csv").write_text("time_ns,x,y,yaw\nabc,1,2,3\n")
    p["gt_bad"] = bad / "gt_bad.csv"
    # --- CARMEN logs
    p["log"] = carmen_log(bad / "ok.log")
    (bad / "huge.log").write_text("FLASER 10000000 1.0 2.0\n")
    p["log_huge"] = bad / "huge.log"
    with gzip.open(bad / "trunc.log.gz", "wb") as f:
        f.write(p["log"].read_bytes())
    gz = (bad / "trunc.log.gz").read_bytes()
    (bad / "trunc.log.gz").write_bytes(gz[: len(gz) // 2])
    p["log_truncgz"] = bad / "trunc.log.gz"
    # --- occupied output folders (must stay as they are)
    (bad / "full").mkdir()
    (bad / "full" / "keep.txt").write_text("mine\n")
    p["full"] = bad / "full"
    p["afile"] = bad / "hello.txt"
    p["twin"] = bad / "twin"
    p["twin"].mkdir()
    shutil.copytree(trial, p["twin"] / "a" / trial.name)
    shutil.copytree(trial, p["twin"] / "b" / trial.name)
    return {k: str(v) for k, v in p.items()}


# --------------------------------------------------------------------------- the table


@dataclass(frozen=True)
class Case:
    id: str
    argv: tuple[str, ...]
    code: int
    fragment: str = ""
    # check reports problems as its output: "problem: ..." lines on stdout, exit 1, stderr empty
    stdout: bool = False

    @property
    def command(self) -> str:
        """The command a case exercises ("app" for the top level: unknown commands/options)."""
        a = self.argv
        if a and a[0] in ("bag", "map", "db", "import") and len(a) > 1:
            return f"{a[0]} {a[1]}"
        return a[0] if a and a[0] in COMMANDS else "app"


def C(id: str, argv: str, code: int = 1, fragment: str = "", stdout: bool = False) -> Case:
    return Case(id, tuple(argv.split()), code, fragment, stdout)


COMMANDS = ("check", "sim", "build-db", "relocalize", "evaluate", "detect", "demo")
RELOC = "relocalize {trial} --map {map} --db {db} --out {out}"
RELOC_G = "relocalize {trial} --map {map} --mode global --out {out}"
BUILD = "build-db {mapping} --out {out}"
EVAL = "evaluate {runs} --gt {manifest} --out {out}"
DETECT = "detect {trial} --map {map} --out {out}"
CARMEN = "import carmen {log} --out {out}"

CASES: list[Case] = [
    # --- bag info
    C("bag-missing", "bag info {tmp}/nothere.bag", 1, "not found"),
    C("bag-empty", "bag info {empty}", 1, "empty"),
    C("bag-garbage", "bag info {garbage}", 1, "not a bag"),
    C("bag-fifo", "bag info {fifo}", 1, "regular"),
    C("bag-device", "bag info /dev/zero", 1, "regular"),
    C("bag-emptydir", "bag info {emptydir}", 1, "not a ros 2 bag"),
    C("bag-text", "bag info {text}", 1, "not a bag"),
    C("bag-half-mcap", "bag info {half_mcap}", 1, "bag"),
    C("bag-meta-garbage", "bag info {meta_garbage}", 1, "not utf-8"),
    C("bag-meta-yaml", "bag info {meta_badyaml}", 1, "not valid yaml"),
    C("bag-meta-text", "bag info {meta_text}", 1, "rosbag2_bagfile_information"),
    C("bag-no-args", "bag info", 2),
    C("bag-bad-flag", "bag info {trial} --bogus", 2),
    C("bag-bad-set", "bag info {trial} --set nonsense", 1, "--set"),
    C("bag-unknown-key", "bag info {trial} --set filter.nope=1", 1, "nope"),
    C("bag-missing-config", "bag info {trial} --config {tmp}/none.yaml", 1, "none.yaml"),
    C("bag-garbage-config", "bag info {trial} --config {garbage}", 1, "config"),
    C("bag-fifo-config", "bag info {trial} --config {fifo}", 1, "config"),
    # --- map info
    C("map-missing", "map info {tmp}/none.yaml", 1, "none.yaml"),
    C("map-fifo", "map info {fifo}", 1, "named pipe"),
    C("map-device", "map info /dev/zero", 1, "regular"),
    C("map-garbage", "map info {garbage}", 1, "map"),
    C("map-dir", "map info {emptydir}", 1, "map"),
    C("map-no-image", "map info {map_noimage}", 1, "nothere.pgm"),
    C("map-trunc-pgm", "map info {map_trunc}", 1, "cannot decode"),
    C("map-fifo-image", "map info {map_fifoimg}", 1, "named pipe"),
    C("map-res-zero", "map info {map_res0}", 1, "resolution"),
    C("map-res-neg", "map info {map_resneg}", 1, "resolution"),
    C("map-no-res", "map info {map_nores}", 1, "resolution"),
    C("map-nan-origin", "map info {map_nanorigin}", 1, "origin"),
    C("map-thresh", "map info {map_thresh}", 1, "occupied_thresh"),
    C("map-list", "map info {map_list}", 1, "map"),
    C("map-mode", "map info {map_mode}", 1, "mode"),
    C("map-no-args", "map info", 2),
    # --- check
    C("check-missing", "check {tmp}/nothere", 1, "not found"),
    C("check-garbage", "check {garbage}", 1, "not a bag"),
    C("check-fifo-map", "check {trial} --map {fifo}", 1, "named pipe", stdout=True),
    C("check-bad-db", "check {trial} --map {map} --db {db_nometa}", 1, "meta.json", stdout=True),
    C("check-no-args", "check", 2),
    # --- sim
    C("sim-world", "sim {out} --world nowhere", 1, "nowhere"),
    C("sim-trials-neg", "sim {out} --trials -1", 1, "trials"),
    C("sim-trials-text", "sim {out} --trials many", 2),
    C("sim-image-size", "sim {out} --image-size 10", 1, "WxH"),
    C("sim-image-zero", "sim {out} --image-size 0x0", 1, "image"),
    C("sim-format", "sim {out} --format zip", 1, "zip"),
    C("sim-env", "sim {out} --env windy", 1, "windy"),
    C("sim-camera-rate", "sim {out} --camera-rate 0", 1, "camera"),
    C("sim-camera-nan", "sim {out} --camera-rate nan", 1, "camera"),
    C("sim-profile", "sim {out} --profile weird", 1, "weird"),
    C("sim-gt-format", "sim {out} --gt-format xyz", 1, "xyz"),
    C("sim-world-fifo", "sim {out} --world {fifo}", 1, "named pipe"),
    C("sim-out-full", "sim {full}", 1, "already"),
    C("sim-out-file", "sim {afile}", 1, "not a folder"),
    C("sim-huge-trials", "sim {out} --set sim.trials=1000000000", 1, "trials"),
    # --- build-db
    C("build-missing", "build-db {tmp}/nothere --out {out}", 1, "not found"),
    C("build-garbage", "build-db {garbage} --out {out}", 1, "not a bag"),
    C("build-fifo", "build-db {fifo} --out {out}", 1, "regular"),
    C("build-meta-garbage", "build-db {meta_garbage} --out {out}", 1, "not utf-8"),
    C("build-corrupt-jpeg", "build-db {jpeg_bag} --out {out}", 1, "corrupt"),
    C("build-topic", BUILD + " --image-topic /nope", 1, "/nope"),
    C("build-rate", BUILD + " --rate -1", 1, "rate"),
    C("build-min-dist", BUILD + " --min-dist -1", 1, "min_dist"),
    C("build-batch", BUILD + " --batch-size 0", 1, "batch_size"),
    C("build-backbone", BUILD + " --backbone vgg", 1, "vgg"),
    C("build-weights-missing", BUILD + " --weights {tmp}/w.pt", 1, "w.pt"),
    C("build-weights-fifo", BUILD + " --weights {fifo}", 1, "fifo"),
    C("build-device", BUILD + " --device tpu", 1, "tpu"),
    C("build-dtype", BUILD + " --set model.dtype=float8", 1, "float8"),
    C("build-tolerance", BUILD + " --set database.pose_tolerance_s=-1", 1, "pose_tolerance_s"),
    C("build-pose-source", BUILD + " --pose-source /nope", 1, "/nope"),
    C("build-out-full", "build-db {mapping} --out {full}", 1, "--force"),
    C("build-out-file", "build-db {mapping} --out {afile}", 1, "--out"),
    C("build-out-under-file", "build-db {mapping} --out {afile}/db", 1, "--out"),
    C("build-no-out", "build-db {mapping}", 2),
    C("build-rate-text", BUILD + " --rate fast", 2),
    # --- relocalize
    C("reloc-missing", "relocalize {tmp}/nothere --map {map} --db {db} --out {out}", 1, "does not exist"),
    C("reloc-garbage", "relocalize {garbage} --map {map} --db {db} --out {out}", 1, "not a bag"),
    C("reloc-fifo", "relocalize {fifo} --map {map} --db {db} --out {out}", 1, "regular"),
    C("reloc-no-db", "relocalize {trial} --map {map} --out {out}", 1, "--db"),
    C("reloc-db-missing", "relocalize {trial} --map {map} --db {tmp}/nodb --out {out}", 1, "nodb"),
    C("reloc-db-nometa", "relocalize {trial} --map {map} --db {db_nometa} --out {out}", 1, "meta.json"),
    C("reloc-db-badmeta", "relocalize {trial} --map {map} --db {db_badmeta} --out {out}", 1, "meta.json"),
    C("reloc-db-fifo", "relocalize {trial} --map {map} --db {db_fifoposes} --out {out}", 1, "named pipe"),
    C("reloc-db-trunc", "relocalize {trial} --map {map} --db {db_truncdesc} --out {out}", 1, "descriptors"),
    C("reloc-db-rows", "relocalize {trial} --map {map} --db {db_fewrows} --out {out}", 1, "rebuild"),
    C("reloc-map-missing", "relocalize {trial} --map {tmp}/m.yaml --db {db} --out {out}", 1, "m.yaml"),
    C("reloc-map-fifo", "relocalize {trial} --map {fifo} --db {db} --out {out}", 1, "named pipe"),
    C("reloc-map-trunc", "relocalize {trial} --map {map_trunc} --db {db} --out {out}", 1, "cannot decode"),
    C("reloc-mode", RELOC + " --mode teleport", 1, "teleport"),
    C("reloc-start-past-end", RELOC + " --start 500", 1, "past the end"),
    C("reloc-start-past-end-global", RELOC_G + " --start 500", 1, "past the end"),
    C("reloc-start-past-end-scan", RELOC + " --mode scan --start 500", 1, "past the end"),
    C("reloc-end-before-start", RELOC + " --start 5 --end 1", 1, "before"),
    C("reloc-backbone", RELOC + " --set model.backbone=resnet50", 1, "built with"),
    C("reloc-nan-global", "relocalize {nan_bag} --map {map} --mode global --out {out}", 1, "no valid ranges"),
    C("reloc-inf-scan", "relocalize {inf_bag} --map {map} --mode scan --out {out}", 1, "no valid ranges"),
    C("reloc-particles", RELOC + " --set filter.particles=0", 1, "particles"),
    C("reloc-time-limit", RELOC + " --set filter.time_limit_s=-5", 1, "time_limit_s"),
    C("reloc-out-full", "relocalize {trial} --map {map} --db {db} --out {full}", 1, "--force"),
    C("reloc-out-file", "relocalize {trial} --map {map} --db {db} --out {afile}", 1, "--out"),
    C("reloc-event-missing", RELOC + " --after-event {tmp}/ev.json", 1, "ev.json"),
    C("reloc-event-garbage", RELOC + " --after-event {events}", 1, "events.json"),
    C("reloc-manifest-bad", "relocalize {manifest_bad} --map {map} --db {db} --out {out}", 1, "manifest"),
    C(
        "reloc-twins",
        "relocalize {twin}/a/trial_01_static {twin}/b/trial_01_static --map {map} --db {db} --out {out}",
        1,
        "share",
    ),
    C("reloc-scan-topic", RELOC + " --scan-topic /nope", 1, "/nope"),
    C("reloc-odom-topic", RELOC + " --odom-topic /nope", 1, "/nope"),
    C("reloc-no-args", "relocalize", 2),
    C("reloc-seed-text", RELOC + " --seed abc", 2),
    # --- evaluate
    C("eval-run-missing", "evaluate {tmp}/norun --gt {manifest} --out {out}", 1, "norun"),
    C("eval-run-empty", "evaluate {emptydir} --gt {manifest} --out {out}", 1, "result"),
    C("eval-gt-missing", "evaluate {runs} --gt {tmp}/gt.csv --out {out}", 1, "gt.csv"),
    C("eval-gt-garbage", "evaluate {runs} --gt {garbage} --out {out}", 1, "garbage"),
    C("eval-gt-fifo", "evaluate {runs} --gt {fifo} --out {out}", 1, "named pipe"),
    C("eval-gt-device", "evaluate {runs} --gt /dev/zero --out {out}", 1, "/dev/zero"),
    C("eval-gt-bad", "evaluate {runs} --gt {gt_bad} --out {out}", 1, "gt_bad.csv"),
    C("eval-calibration-missing", EVAL + " --calibration {tmp}/c.yaml", 1, "c.yaml"),
    C("eval-calibration-bad", EVAL + " --calibration {calib_bad}", 1, "calib.yaml"),
    C("eval-calibration-fifo", EVAL + " --calibration {fifo}", 1, "named pipe"),
    C("eval-success-dist", EVAL + " --success-dist -1", 1, "success_dist"),
    C("eval-rotation", EVAL + " --rotation sideways", 1, "sideways"),
    C("eval-out-full", "evaluate {runs} --gt {manifest} --out {full}", 1, "--force"),
    C("eval-bad-result", "evaluate {run_badresult} --gt {manifest} --out {out}", 1, "result.json"),
    C("eval-fifo-trace", "evaluate {run_fifotrace} --gt {manifest} --out {out}", 1, "named pipe"),
    C("eval-no-gt", "evaluate {runs}", 2),
    # --- detect
    C("detect-missing", "detect {tmp}/nothere --map {map} --out {out}", 1, "not found"),
    C("detect-map-missing", "detect {trial} --map {tmp}/m.yaml --out {out}", 1, "m.yaml"),
    C("detect-map-fifo", "detect {trial} --map {fifo} --out {out}", 1, "named pipe"),
    C("detect-pose-short", DETECT + " --initial-pose 1,2", 1, "x,y,yaw"),
    C("detect-pose-offmap", DETECT + " --initial-pose 500,500,0", 1, "map"),
    C("detect-detector", DETECT + " --detector magic", 1, "magic"),
    C("detect-truth", DETECT + " --truth a,b", 1, "--truth"),
    C("detect-nan", "detect {nan_bag} --map {map} --out {out} --initial-pose 1,3.5,0", 1, "no valid ranges"),
    C("detect-out-full", "detect {trial} --map {map} --out {full}", 1, "--force"),
    C("detect-threshold-text", DETECT + " --threshold high", 2),
    C("detect-no-map", "detect {trial}", 2),
    # --- import carmen
    C("carmen-missing", "import carmen {tmp}/none.log --out {out}", 1, "not found"),
    C("carmen-fifo", "import carmen {fifo} --out {out}", 1, "named pipe"),
    C("carmen-device", "import carmen /dev/zero --out {out}", 1, "regular"),
    C("carmen-dir", "import carmen {emptydir} --out {out}", 1, "folder"),
    C("carmen-empty", "import carmen {empty} --out {out}", 1, "empty"),
    C("carmen-garbage", "import carmen {garbage} --out {out}", 1, "carmen"),
    C("carmen-huge-count", "import carmen {log_huge} --out {out}", 1, "--skip-malformed"),
    C("carmen-trunc-gz", "import carmen {log_truncgz} --out {out}", 1, "trunc.log.gz"),
    C("carmen-fov", CARMEN + " --fov-deg 0", 1, "--fov-deg"),
    C("carmen-resolution", CARMEN + " --resolution 0", 1, "resolution"),
    C("carmen-noise", CARMEN + " --odom-noise 1,2", 1, "--odom-noise"),
    C("carmen-format", CARMEN + " --format zip", 1, "zip"),
    C("carmen-scan-rate", CARMEN + " --scan-rate 0", 1, "--scan-rate"),
    C("carmen-out-full", "import carmen {log} --out {full}", 1, "--out"),
    C("carmen-no-out", "import carmen {log}", 2),
    # --- db info / sparsify / plot
    C("dbinfo-missing", "db info {tmp}/nodb", 1, "nodb"),
    C("dbinfo-badmeta", "db info {db_badmeta}", 1, "meta.json"),
    C("dbinfo-fifo", "db info {db_fifoposes}", 1, "named pipe"),
    C("dbinfo-file", "db info {garbage}", 1, "garbage"),
    C("sparsify-neg", "db sparsify {db} --out {out} --min-dist -1", 1, "min"),
    C("sparsify-same", "db sparsify {db} --out {db}", 1, "other than"),
    C("sparsify-out-full", "db sparsify {db} --out {full}", 1, "--force"),
    C("sparsify-bad-db", "db sparsify {db_truncdesc} --out {out}", 1, "descriptors"),
    C("dbplot-map", "db plot {db} --map {tmp}/m.yaml --out {tmp}/out.png", 1, "m.yaml"),
    C("dbplot-bag", "db plot {db} --map {map} --bag {garbage} --out {tmp}/out.png", 1, "not a bag"),
    # --- demo and the app itself
    C("demo-samples-missing", "demo --samples {tmp}/nosamples --out {out}", 1, "nosamples"),
    C("demo-samples-empty", "demo --samples {emptydir} --out {out}", 1, "manifest.json"),
    C("demo-simulate-text", "demo --simulate many", 2),
    C("app-unknown-command", "teleport", 2),
    C("app-unknown-option", "--frobnicate", 2),
]


def test_the_table_is_large_and_covers_every_command() -> None:
    ids = [c.id for c in CASES]
    assert len(ids) == len(set(ids))
    assert len(CASES) >= 100
    commands = {c.command for c in CASES}
    expected = {
        "bag info", "map info", "check", "sim", "build-db", "relocalize", "evaluate",
        "detect", "import carmen", "db info", "db sparsify", "db plot", "demo",
    }  # fmt: skip
    assert expected <= commands


# --------------------------------------------------------------------------- the contract


def _snapshot(path: Path) -> object:
    """Content of a file or folder tree: sha256 per regular file, the kind for anything else."""
    if not os.path.lexists(path):
        return None
    st = os.lstat(path)
    if stat.S_ISREG(st.st_mode):
        return hashlib.sha256(path.read_bytes()).hexdigest()
    if stat.S_ISDIR(st.st_mode):
        return {c.name: _snapshot(c) for c in sorted(path.iterdir())}
    return stat.S_IFMT(st.st_mode)


def _leftovers(out: Path) -> list[str]:
    parent = out.parent
    if not parent.is_dir():
        return []
    return sorted(p.name for p in parent.iterdir() if p.name.startswith(f".{out.name}."))


class _Hang(Exception):
    pass


@pytest.fixture
def alarm() -> Iterator[None]:
    """A reader blocked on a named pipe fails the case instead of hanging the suite."""

    def on_alarm(signum: int, frame: object) -> None:
        raise _Hang("the command blocked (a reader opened a named pipe or a device?)")

    old = signal.signal(signal.SIGALRM, on_alarm)
    signal.alarm(60)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, old)


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_input(
    case: Case, inputs: dict[str, str], tmp_path: Path, capfd: pytest.CaptureFixture[str], alarm: None
) -> None:
    out = tmp_path / "out"
    values = {**inputs, "tmp": str(tmp_path), "out": str(out)}
    argv = [a.format(**values) for a in case.argv]
    named = [Path(a) for a in argv if a != str(out) and os.path.lexists(a) and not a.startswith("/dev/")]
    outs = [Path(argv[i + 1]) for i, a in enumerate(argv[:-1]) if a in ("--out", "-o")]
    if case.argv and case.argv[0] == "sim" and len(argv) > 1:
        outs.append(Path(argv[1]))
    before = {p: _snapshot(p) for p in named}
    out_before = {p: _snapshot(p) for p in outs}

    capfd.readouterr()
    code = main(argv)
    cap = capfd.readouterr()
    err = cap.err

    assert code == case.code, f"{argv}\nstdout: {cap.out}\nstderr: {err}"
    assert "Traceback" not in err + cap.out
    lines = [ln for ln in err.splitlines() if ln.strip()]
    if case.stdout:
        assert lines == [], err
        problems = [ln for ln in cap.out.splitlines() if ln.startswith("problem: ")]
        assert any(case.fragment.lower() in p.lower() for p in problems), cap.out
    elif case.code == 1:
        assert len(lines) == 1, f"expected one line on stderr, got:\n{err}"
        assert lines[0].startswith("error: "), lines[0]
        assert case.fragment.lower() in lines[0].lower(), lines[0]
        assert len(lines[0]) <= 420, lines[0]
    for p in named:
        if p not in outs:
            assert _snapshot(p) == before[p], f"input {p} changed"
    for p in outs:
        assert _snapshot(p) == out_before[p], f"--out {p} changed though the command failed"
        assert _leftovers(p) == [], f"temporaries left beside {p}"


# --------------------------------------------------------------------------- interruptions


@pytest.mark.parametrize(
    ("sig", "code", "line"), [(signal.SIGINT, 130, "interrupted"), (signal.SIGTERM, 143, "terminated")]
)
@pytest.mark.parametrize("command", ["relocalize", "build-db"])
def test_interrupt_prints_one_line_and_leaves_out_absent(
    command: str, sig: int, code: int, line: str, inputs: dict[str, str], tmp_path: Path
) -> None:
    """Ctrl-C (SIGINT) or SIGTERM while the output is being written: one line, 128 + signal,
    no --out and no hidden temporaries (the embedding cache a killed build-db resumes from
    is the one thing allowed to stay)."""
    import subprocess
    import sys
    import time

    out = tmp_path / "out"
    if command == "relocalize":
        argv = [
            "relocalize",
            inputs["trial"],
            "--map",
            inputs["map"],
            "--db",
            inputs["db"],
            "--out",
            str(out),
        ]
    else:
        argv = ["build-db", inputs["mapping"], "--out", str(out)]
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parent.parent))
    before = _snapshot(Path(inputs["trial" if command == "relocalize" else "mapping"]))
    p = subprocess.Popen(
        [sys.executable, "-m", "vprtool", *argv],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    lock = tmp_path / ".out.lock"
    t_end = time.monotonic() + 120
    while not lock.exists() and p.poll() is None and time.monotonic() < t_end:
        time.sleep(0.01)
    assert p.poll() is None, "the command ended before it started writing --out"
    p.send_signal(sig)
    _, err = p.communicate(timeout=120)
    assert p.returncode == code, err
    assert [ln for ln in err.splitlines() if ln.strip()] == [line]
    assert not out.exists()
    assert [n for n in _leftovers(out) if n != ".out.cache"] == []
    assert _snapshot(Path(inputs["trial" if command == "relocalize" else "mapping"])) == before
