"""``events.json`` of ``vprtool detect``: the kidnaps it detected (s from the bag's first message)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from vprtool.errors import RunError
from vprtool.io.files import atomic_write_json
from vprtool.io.runs._json import (
    JsonObject,
    extra_keys,
    jsonable,
    load_json,
    num,
    opt_int,
    opt_num,
    opt_str,
    pose_json,
    read_pose,
)

# =========================================================================== events.json


@dataclass(frozen=True)
class KidnapEvent:
    """One detected kidnap (s from the bag's first message): ``t_s`` when it was detected,
    ``t_start_s`` when the score first crossed the threshold, ``t_end_s`` when it recovered
    (None if never); ``score`` the most extreme score."""

    t_s: float
    score: float | None = None
    t_start_s: float | None = None
    t_end_s: float | None = None

    def to_json(self) -> JsonObject:
        return {"t_s": self.t_s, "score": self.score, "t_start_s": self.t_start_s, "t_end_s": self.t_end_s}


@dataclass(frozen=True)
class EventsFile:
    """``events.json`` of ``vprtool detect``. Only ``events`` is required when reading; the
    rest describes the run (``initial_pose`` (x, y, yaw) in ``map``; ``evaluation`` the
    detection score against true kidnap times, when they were given)."""

    events: Sequence[KidnapEvent]
    bag: str | None = None
    map: str | None = None
    detector: str | None = None
    threshold: float | None = None
    release: float | None = None
    fires: str | None = None
    min_duration_s: float | None = None
    armed_at_s: float | None = None
    bag_start_ns: int | None = None
    duration_s: float | None = None
    initial_pose: tuple[float, float, float] | None = None
    updates: int | None = None
    scans: int | None = None
    evaluation: Mapping[str, object] | None = None
    notes: Sequence[str] = ()
    extra: Mapping[str, Any] = field(default_factory=dict)
    path: Path | None = field(default=None, compare=False)

    def start_s(self, index: int = 0) -> float:
        """Detection time (s from bag start) of event ``index``; RunError when there is none."""
        name = self.path or "the events file"
        if not self.events:
            raise RunError(f"{name} holds no kidnap event: nothing to relocalize after")
        if not 0 <= index < len(self.events):
            raise RunError(f"{name} has {len(self.events)} event(s); there is no event {index + 1}")
        return self.events[index].t_s


_EVENT_HEAD = (
    "bag", "map", "detector", "threshold", "release", "fires", "min_duration_s", "armed_at_s",
    "bag_start_ns", "duration_s",
)  # fmt: skip


def write_events(path: Path, ev: EventsFile) -> Path:
    """Write ``events.json`` (key order as detect has always used), atomically."""
    d: JsonObject = {k: getattr(ev, k) for k in _EVENT_HEAD}
    d["initial_pose"] = pose_json(ev.initial_pose)
    d["updates"] = ev.updates
    d["scans"] = ev.scans
    d["events"] = [e.to_json() for e in ev.events]
    d["evaluation"] = ev.evaluation
    d["notes"] = list(ev.notes)
    d.update({k: v for k, v in ev.extra.items() if k not in d})
    atomic_write_json(Path(path), jsonable(d))
    return Path(path)


def read_events(path: Path) -> EventsFile:
    """Read an ``events.json`` of ``vprtool detect`` (at least ``events: [{t_s}, ...]``)."""
    path = Path(path)
    fix = "pass the events.json written by vprtool detect"
    d = load_json(path, "detected kidnap events", fix)
    raw = d.get("events")
    if not isinstance(raw, list) or not all(isinstance(e, dict) and "t_s" in e for e in raw):
        raise RunError(f"{path} is not an events.json written by vprtool detect (no events[].t_s list)")
    events = tuple(
        KidnapEvent(
            t_s=num(e["t_s"], f"{path}: events[{i}].t_s", fix),
            score=opt_num(e.get("score"), f"{path}: events[{i}].score", fix),
            t_start_s=opt_num(e.get("t_start_s"), f"{path}: events[{i}].t_start_s", fix),
            t_end_s=opt_num(e.get("t_end_s"), f"{path}: events[{i}].t_end_s", fix),
        )
        for i, e in enumerate(raw)
    )
    ip = d.get("initial_pose")
    pose = read_pose(ip, f"{path}: initial_pose", fix) if isinstance(ip, dict) else None
    opt = {k: opt_num(d.get(k), f"{path}: {k}", fix) for k in ("threshold", "release", "min_duration_s")}
    ev = d.get("evaluation")
    return EventsFile(
        events=events,
        bag=opt_str(d.get("bag")),
        map=opt_str(d.get("map")),
        detector=opt_str(d.get("detector")),
        fires=opt_str(d.get("fires")),
        armed_at_s=opt_num(d.get("armed_at_s"), f"{path}: armed_at_s", fix),
        bag_start_ns=opt_int(d.get("bag_start_ns"), f"{path}: bag_start_ns", fix),
        duration_s=opt_num(d.get("duration_s"), f"{path}: duration_s", fix),
        initial_pose=pose,
        updates=opt_int(d.get("updates"), f"{path}: updates", fix),
        scans=opt_int(d.get("scans"), f"{path}: scans", fix),
        evaluation=ev if isinstance(ev, dict) else None,
        notes=tuple(str(n) for n in d.get("notes") or ()),
        extra=extra_keys(
            d, (*_EVENT_HEAD, "initial_pose", "updates", "scans", "events", "evaluation", "notes")
        ),
        path=path,
        **opt,
    )
