"""Which topic and which frame serves each role (scan, odometry, image; map, odom, base, laser,
camera) in a bag: given in the config (``topics.*``, ``frames.*``, the ``--scan-topic`` ...
flags) or auto-detected by message type and from the message headers and the TF tree.

Every command that reads a bag resolves its roles here, so that the rules and the error
messages are the same everywhere: when several topics fit a role the error lists them and the
exact flag that picks one; when none fits it says which message type is needed.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from vprtool.config import FramesConfig, TopicsConfig
from vprtool.core.tf import TfBuffer
from vprtool.errors import BagError, ConfigError, RunError, TfError
from vprtool.io.bag_types import IMAGE_TYPES, ODOM_TYPES, SCAN_TYPES, TF_TYPES, normalize_msgtype

#: role → (accepted message types, CLI flag, words used in messages)
ROLE_TYPES: dict[str, tuple[tuple[str, ...], str, str]] = {
    "scan": (SCAN_TYPES, "--scan-topic", "laser scan"),
    "odom": (ODOM_TYPES, "--odom-topic", "odometry"),
    "image": (IMAGE_TYPES, "--image-topic", "image"),
}
#: ``topics.odom`` value meaning "odometry from TF odom→base".
ODOM_FROM_TF = "tf"
TIME_SOURCES = ("header", "receive")


class AmbiguousTopicError(BagError):
    """Several topics fit a role; ``candidates`` (sorted) and ``flag`` pick one."""

    def __init__(self, message: str, role: str, candidates: list[str], flag: str) -> None:
        super().__init__(message)
        self.role = role
        self.candidates = candidates
        self.flag = flag


@dataclass(frozen=True)
class Topics:
    """The chosen topics. ``odom`` is None when odometry comes from TF (``odom_from_tf``).

    ``notes``: one line per choice that the user did not make (auto-detected, fallback).
    """

    scan: str | None = None
    odom: str | None = None
    image: str | None = None
    odom_from_tf: bool = False
    notes: tuple[str, ...] = ()


@dataclass(frozen=True)
class Frames:
    """Frame names of a bag (leading ``/`` removed). ``sources``: role → where the name came from."""

    map: str
    odom: str
    base: str
    laser: str | None
    camera: str | None
    sources: dict[str, str] = field(default_factory=dict)


def _topic_table(bag: Any) -> tuple[str, dict[str, str]]:
    """``(path, {topic: ROS 2 type})`` of a BagReader or a BagInfo."""
    topics = bag.topics
    items = topics.values() if isinstance(topics, dict) else topics
    return str(bag.path), {t.name: normalize_msgtype(t.msgtype) for t in items}


@dataclass(frozen=True)
class TopicWording:
    """How one topic chooser words its four errors: ``str.format`` templates over the fields
    ``topic`` (the given one), ``path``, ``type`` (the given topic's type), ``what``, ``types``,
    ``listing`` (the candidates, or "none"), ``others`` (every topic with its type), ``flag``,
    ``cands`` (all candidates), ``first`` and ``second`` (the first two)."""

    wrong_type: str
    not_in_bag: str
    no_topic: str
    several: str


_ROLE_WORDING = TopicWording(
    wrong_type="topic {topic} in {path} is a {type}, not a {what} topic ({types}); {what} topics "
    "in this bag: {listing}; choose one with {flag} TOPIC",
    not_in_bag="topic {topic} is not in {path}; {what} topics ({types}) in this bag: {listing}; "
    "choose one with {flag} TOPIC",
    no_topic="no {what} topic in {path}: needs a {types} topic; topics in this bag: {others}",
    several="several {what} topics in {path}: {cands}; choose one with {flag} {first} (or {flag} {second})",
)


def choose_topic(
    path: str,
    table: dict[str, str],
    msgtypes: Sequence[str],
    given: str | None,
    *,
    what: str,
    role: str,
    flag: str,
    types: str,
    wording: TopicWording,
) -> str:
    """The topic of ``table`` (``{topic: type}``, sorted by name) for ``what`` (the role's name
    in messages; ``role`` goes into :class:`AmbiguousTopicError`).

    Given: it must be in the bag with one of ``msgtypes`` (any ROS spelling). None: the single
    topic of those types. Otherwise BagError worded by ``wording`` (``types``: the accepted
    types as the message shows them; ``flag``: the flag that picks a topic);
    :class:`AmbiguousTopicError` when several fit.
    """
    want = {normalize_msgtype(m) for m in msgtypes}
    cands = [t for t, ty in table.items() if ty in want]
    fields = {"path": path, "what": what, "flag": flag, "types": types, "topic": given}
    if given is not None:
        ty = table.get(given)
        if ty in want:
            return given
        fields["listing"] = ", ".join(cands) if cands else "none"
        template = wording.not_in_bag if ty is None else wording.wrong_type
        raise BagError(template.format(type=ty, **fields))
    if len(cands) == 1:
        return cands[0]
    if not cands:
        others = ", ".join(f"{t} ({ty})" for t, ty in table.items()) or "none"
        raise BagError(wording.no_topic.format(others=others, **fields))
    message = wording.several.format(cands=", ".join(cands), first=cands[0], second=cands[1], **fields)
    raise AmbiguousTopicError(message, role, cands, flag)


def _pick(path: str, table: dict[str, str], role: str, given: str | None) -> tuple[str, str | None]:
    """``(topic, note)`` for one role; BagError when the given topic is wrong or the choice is unclear."""
    types, flag, what = ROLE_TYPES[role]
    topic = choose_topic(
        path, dict(sorted(table.items())), types, given, what=what, role=role, flag=flag, types=" or ".join(types),
        wording=_ROLE_WORDING,
    )  # fmt: skip
    if given is not None:
        return topic, None
    return topic, f"{what}: {topic} (the only {types[0].rsplit('/', 1)[-1]} topic)"


def resolve_topics(bag: Any, topics: TopicsConfig, need: Iterable[str] = ("scan", "odom", "image")) -> Topics:
    """Choose the topic of each role in ``need`` (``"scan"``, ``"odom"``, ``"image"``).

    ``bag``: a :class:`~vprtool.io.bags.BagReader` or its :class:`~vprtool.io.bags.BagInfo`.
    A role set in ``topics`` must name a topic of the right type. Unset: the one topic of the
    role's type. Odometry falls back to TF ``odom→base`` when the bag has no
    ``nav_msgs/msg/Odometry`` topic but has TF (``topics.odom: tf`` asks for it explicitly).
    Raises BagError naming the candidates and the flag (``--scan-topic``, ``--odom-topic``,
    ``--image-topic``).
    """
    path, table = _topic_table(bag)
    want = set(need)
    unknown = want - set(ROLE_TYPES)
    if unknown:
        raise ConfigError(f"unknown topic role(s) {sorted(unknown)}; roles are scan, odom, image")
    chosen: dict[str, str | None] = {"scan": None, "odom": None, "image": None}
    notes: list[str] = []
    from_tf = False
    for role in ("scan", "odom", "image"):
        if role not in want:
            continue
        given = getattr(topics, role)
        if role == "odom":
            has_tf = any(ty in TF_TYPES for ty in table.values())
            has_odom = any(ty in ODOM_TYPES for ty in table.values())
            if given == ODOM_FROM_TF or (given is None and not has_odom and has_tf):
                if not has_tf:
                    raise BagError(
                        f"--odom-topic tf asks for odometry from TF, but {path} has no /tf topic; "
                        "give a nav_msgs/msg/Odometry topic with --odom-topic TOPIC"
                    )
                from_tf = True
                if given is None:
                    notes.append("odometry: no nav_msgs/msg/Odometry topic; using TF odom→base instead")
                continue
            if given is None and not has_odom:
                raise BagError(
                    f"no odometry in {path}: needs a nav_msgs/msg/Odometry topic or TF odom→base "
                    "on /tf; record one of them"
                )
        topic, note = _pick(path, table, role, given)
        chosen[role] = topic
        if note:
            notes.append(note)
    return Topics(chosen["scan"], chosen["odom"], chosen["image"], from_tf, tuple(notes))


def _strip(name: str | None) -> str | None:
    return name.lstrip("/") if name else None


def _first(bag: Any, topic: str | None) -> Any:
    if topic is None:
        return None
    for _, _, msg in bag.messages([topic], decode_images=False):
        return msg
    return None


def _child_of(tf: TfBuffer | None, parent: str) -> str | None:
    """The frame a dynamic TF edge from ``parent`` leads to (odom→base), if exactly one."""
    if tf is None:
        return None
    kids = sorted({c for p, c, static, _ in tf.edges() if p == parent and not static})
    return kids[0] if len(kids) == 1 else None


def auto_base_frame(bag: Any, odom_frame: str = "odom", tf: TfBuffer | None = None) -> str | None:
    """The robot's base frame when nobody named it: the ``child_frame_id`` all Odometry topics
    agree on (``/odom`` and ``/odometry/filtered`` both say ``base_footprint``), else the one
    frame TF moves from ``odom_frame``; None when neither tells."""
    _, table = _topic_table(bag)
    kids = set()
    for topic in sorted(t for t, ty in table.items() if ty in ODOM_TYPES):
        msg = _first(bag, topic)
        if msg is not None and msg.child_frame_id:
            kids.add(str(msg.child_frame_id).lstrip("/"))
    if len(kids) == 1:
        return kids.pop()
    return _child_of(tf, odom_frame.lstrip("/"))


def resolve_frames(bag: Any, frames: FramesConfig, topics: Topics, tf: TfBuffer | None = None) -> Frames:
    """Frame names for the chosen topics.

    Given names win (``--base-frame``, ``--set frames.KEY=NAME``). Otherwise: ``map`` is
    "map"; ``odom`` and ``base`` come from the odometry's ``header.frame_id`` and
    ``child_frame_id`` (with TF odometry: ``odom`` and the one frame TF moves from it);
    ``laser`` and ``camera`` from the first scan's / image's ``header.frame_id``. ``tf`` (the
    bag's TF buffer) is only needed for TF odometry without a given base frame.
    """
    if frames.time_source not in TIME_SOURCES:
        raise ConfigError(f"frames.time_source must be header or receive, not {frames.time_source!r}")
    src: dict[str, str] = {}

    def pick(role: str, auto: str | None, how: str, default: str | None = None) -> str | None:
        given = _strip(getattr(frames, role))
        if given:
            src[role] = "given"
            return given
        if auto:
            src[role] = how
            return _strip(auto)
        if default is not None:
            src[role] = "default"
        return default

    odom_msg = _first(bag, topics.odom)
    o_frame = str(odom_msg.frame_id) if odom_msg is not None and odom_msg.frame_id else None
    b_frame = str(odom_msg.child_frame_id) if odom_msg is not None and odom_msg.child_frame_id else None
    map_f = pick("map", None, "", "map")
    odom_f = pick("odom", o_frame, f"header of {topics.odom}", "odom")
    assert map_f is not None and odom_f is not None
    how = f"child_frame_id of {topics.odom}"
    if not b_frame and not frames.base:
        # TF odometry, or no odometry topic chosen: what all Odometry topics agree on, else TF
        b_frame = auto_base_frame(bag, odom_f, tf)
        how = f"TF {odom_f}→child" if topics.odom_from_tf else "odometry child frame / TF"
    base_f = pick("base", b_frame, how)
    if base_f is None:
        raise BagError(
            f"cannot tell the robot's base frame in {bag.path}: no odometry child frame and no single "
            f"frame moved by TF from {odom_f!r}; give it with --base-frame NAME"
        )
    scan_msg = _first(bag, topics.scan)
    laser_f = pick("laser", scan_msg.frame_id if scan_msg is not None else None, f"header of {topics.scan}")
    img_msg = _first(bag, topics.image)
    cam_f = pick("camera", img_msg.frame_id if img_msg is not None else None, f"header of {topics.image}")
    return Frames(map_f, odom_f, base_f, laser_f, cam_f, src)


def tf_tree(bag: Any, tf: TfBuffer | None = None) -> list[str]:
    """One line per TF edge: ``parent → child  static`` or ``parent → child  dynamic 20.0 Hz``."""
    buf = tf if tf is not None else bag.read_tf()
    lines = []
    for parent, child, static, n in buf.edges():
        if static:
            lines.append(f"{parent} → {child}  static")
            continue
        rng = buf.time_range(parent, child)
        dur = (rng[1] - rng[0]) * 1e-9 if rng else 0.0
        rate = (n - 1) / dur if dur > 0 and n > 1 else 0.0
        lines.append(f"{parent} → {child}  dynamic {rate:.1f} Hz")
    return lines


def describe_roles(bag: Any, cfg: Any) -> list[str]:
    """``bag info``'s extra lines: the TF tree, then the topic and frame each role would use
    (or, per role, the one-line reason it cannot be chosen). ``cfg``: a full Config."""
    lines: list[str] = []
    tf = bag.read_tf() if bag.topics_of_type(*TF_TYPES) else None
    tree = tf_tree(bag, tf) if tf is not None else []
    lines.append("TF tree" + ("" if tree else ": none (no /tf or /tf_static)"))
    lines.extend(f"  {row}" for row in tree)
    lines.append("roles")
    chosen: dict[str, Any] = {}
    odom_from_tf = False
    for role in ("scan", "odom", "image"):
        try:
            t = resolve_topics(bag, cfg.topics, need=(role,))
        except BagError as e:
            lines.append(f"  {role:<6} topic  -  ({e})")
            continue
        chosen[role] = getattr(t, role)
        odom_from_tf = odom_from_tf or t.odom_from_tf
        name = "TF odom→base" if role == "odom" and t.odom_from_tf else chosen[role]
        lines.append(f"  {role:<6} topic  {name}")
    topics = Topics(chosen.get("scan"), chosen.get("odom"), chosen.get("image"), odom_from_tf)
    try:
        f = resolve_frames(bag, cfg.frames, topics, tf)
    except (BagError, ConfigError) as e:
        lines.append(f"  frames: {e}")
        return lines
    for role in ("map", "odom", "base", "laser", "camera"):
        name = getattr(f, role)
        how = f.sources.get(role, "")
        lines.append(f"  {role:<6} frame  {name or '-'}" + (f"  ({how})" if how and name else ""))
    return lines


@dataclass
class RobotBag:
    """Everything a command needs to read a robot's bag the same way: the chosen topics and
    frames, the TF buffer for mounts, the odometry track, the laser mount (from TF at the first
    scan, or ``frames.laser_pose``) and the camera's yaw relative to the base."""

    topics: Topics
    frames: Frames
    tf: Any
    odom: Any
    mount: Any
    laser_pose: NDArray[np.float64]  # (x, y, 0) of the laser in base, after prepare_scan
    camera_yaw: float
    first_scan_ns: int
    notes: list[str]


def open_robot(bag: Any, cfg: Any, need: Iterable[str] = ("scan", "odom")) -> RobotBag:
    """Resolve topics, frames, odometry and sensor mounts of ``bag`` from the ``topics`` and
    ``frames`` config sections (one rule for relocalize, detect and check). Raises BagError /
    TfError with the flag that fixes the problem."""
    from vprtool.io.mounts import camera_yaw, filter_laser_pose, laser_mount, mount_tf_from_bag
    from vprtool.io.odometry import read_odometry

    need = tuple(need)
    topics = resolve_topics(bag, cfg.topics, need=need)
    mtf = mount_tf_from_bag(bag)
    frames = resolve_frames(bag, cfg.frames, topics, mtf.buf)
    odom = read_odometry(bag, topics.odom, frames.odom, frames.base, cfg.frames.time_source, mtf.buf)
    assert topics.scan is not None
    first = next(iter(bag.messages([topics.scan])), None)
    if first is None:
        raise BagError(f"{bag.path}: scan topic {topics.scan} is empty; choose another with --scan-topic")
    t0 = int(first[2].t_ns)
    mount = laser_mount(mtf, frames.base, frames.laser or first[2].frame_id, t0, cfg.frames.laser_pose)
    cam = 0.0
    notes = list(topics.notes)
    if "image" in need and topics.image is not None:
        try:
            cam = camera_yaw(mtf, frames.base, frames.camera, t0, cfg.frames.camera_pose)
        except TfError:
            # as build-db: without a camera transform the camera looks along the base
            notes.append(
                f"no TF {frames.base}→{frames.camera}: camera assumed to look forward "
                "(give it with --set frames.camera_pose=x,y,yaw)"
            )
    rep = odom.report() if hasattr(odom, "report") else ""
    if rep:
        notes.append(rep)
    return RobotBag(topics, frames, mtf, odom, mount, filter_laser_pose(mount), cam, t0, notes)


def initial_pose_from_tf(
    tf: TfBuffer, t_ns: int, map_frame: str, base_frame: str
) -> tuple[tuple[float, float, float], int]:
    """Pose of ``base_frame`` in ``map_frame`` (m, rad) at ``t_ns`` (a run's first scan), or at
    the first ``map → odom`` stamp after it; returns the pose and the time (ns) it holds at.
    RunError naming ``--initial-pose`` when the bag's TF has neither."""
    try:
        p = tf.lookup(map_frame, base_frame, t_ns)
        return (float(p[0]), float(p[1]), float(p[2])), t_ns
    except TfError as first:
        for a, b in ((map_frame, "odom"), ("odom", map_frame)):
            try:
                rng = tf.time_range(a, b)
            except TfError:
                continue
            if rng is not None and rng[0] >= t_ns:
                p = tf.lookup(map_frame, base_frame, rng[0])
                return (float(p[0]), float(p[1]), float(p[2])), rng[0]
        raise RunError(
            f"no initial pose: the bag has no {map_frame}→{base_frame} transform at its first "
            f"scan ({first}); give the start pose with --initial-pose x,y,yaw"
        ) from None
