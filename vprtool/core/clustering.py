"""DBSCAN on the matched database poses and the initial pose(s) it gives (thesis section 3.4).

The input is one row per retrieval match (``retrieval.Matches`` flattened): the map-frame
position of the matched database image, the query that produced it and its descriptor
distance. DBSCAN (scikit-learn) groups the positions; each cluster then carries its votes.

Thesis fallback: the thesis code starts at ``min_samples = 15`` and lowers it by one until
DBSCAN finds a cluster. A cluster exists at ``min_samples = m`` exactly when some point has
at least ``m`` neighbours within ``eps`` (itself included), so the loop's answer is
``min(min_samples, max neighbour count)``, computed directly here, never below
``min_samples_floor``. With the default floor of 1 every non-empty input yields a cluster
(at 1, isolated points become singleton clusters); ``ClusterResult.min_samples_used`` says
how far it had to go, so a caller can treat a low value as weak evidence.

Two ways to turn clusters into initial poses:

- thesis: centroid of the largest cluster; yaw = circular mean of the matched database yaws
  (:func:`thesis_initial_pose`);
- default: every match says ``yaw(t_ref) = db_yaw - (odom_yaw(t_query) - odom_yaw(t_ref))``
  (:func:`yaws_from_rotation`), clusters are ranked by distinct queries, then votes, then
  mean descriptor distance, and the top K become weighted hypotheses
  (:func:`hypotheses`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from vprtool.core.geometry import circular_mean, circular_std, wrap_angle


@dataclass
class Cluster:
    """One DBSCAN cluster of matches.

    ``members`` index the match arrays given to :func:`cluster_matches`; ``votes`` is the
    number of matches in it (= ``size``), ``queries`` the number of distinct queries among
    them, ``mean_distance`` their mean descriptor distance, ``x``/``y`` the centroid of
    their positions (``map`` frame, metres).
    """

    label: int
    members: NDArray[np.int64]
    size: int
    votes: int
    queries: int
    mean_distance: float
    x: float
    y: float

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary: every field but the member list, in field order."""
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self) if f.name != "members"}


@dataclass
class ClusterResult:
    """DBSCAN labels (-1 = noise) for every match and the clusters, best first."""

    labels: NDArray[np.int64]
    clusters: list[Cluster]
    eps: float
    min_samples: int
    min_samples_used: int

    def __iter__(self) -> Iterator[Cluster]:
        return iter(self.clusters)

    def __len__(self) -> int:
        return len(self.clusters)

    def largest(self) -> Cluster | None:
        """The cluster with most members (thesis choice); ties go to the lower label."""
        if not self.clusters:
            return None
        return min(self.clusters, key=lambda c: (-c.size, c.label))


@dataclass(frozen=True)
class Hypothesis:
    """An initial pose hypothesis in ``map`` (metres, radians) at the reference time ``t_ref``.

    The one hypothesis type of the pipeline: clustering makes it (``source`` ``cluster``),
    the scan check (:func:`vprtool.core.scanmatch.refine_hypotheses`) moves it to where the
    scan fits and fills ``scan_score``/``kept``, or adds one found around all the matches
    (``source`` ``matches``, ``label`` -1). ``weight``: share of the votes among the
    hypotheses (sum 1). ``vpr_x/vpr_y/vpr_yaw``: the pose retrieval gave, before any scan
    check (``vpr_yaw`` None when retrieval gave no yaw). ``extent``: the box
    (xmin, ymin, xmax, ymax) of the cluster's matched positions, where a scan check looks.
    ``kept``: whether it seeds particles (a scan-checked hypothesis far worse than the best
    does not).
    """

    x: float
    y: float
    yaw: float
    weight: float
    label: int
    votes: int
    queries: int
    yaw_std: float | None = None
    extent: tuple[float, float, float, float] | None = None
    vpr_x: float | None = None
    vpr_y: float | None = None
    vpr_yaw: float | None = None
    scan_score: float | None = None
    source: str = "cluster"
    kept: bool = True

    def __post_init__(self) -> None:
        # retrieval's own estimate is the pose itself until a scan check moves it
        if self.vpr_x is None:
            object.__setattr__(self, "vpr_x", self.x)
            object.__setattr__(self, "vpr_y", self.y)
            if self.source == "cluster":
                object.__setattr__(self, "vpr_yaw", self.yaw)

    @property
    def pose(self) -> NDArray[np.float64]:
        return np.array([self.x, self.y, self.yaw], dtype=np.float64)

    def as_tuple(self) -> tuple[float, float, float, float]:
        return (self.x, self.y, self.yaw, self.weight)

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["extent"] = list(self.extent) if self.extent is not None else None
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Hypothesis:
        """Inverse of :meth:`to_dict` (unknown keys are ignored)."""
        names = {f.name for f in dataclasses.fields(cls)}
        kw = {k: v for k, v in d.items() if k in names}
        if kw.get("extent") is not None:
            kw["extent"] = tuple(float(v) for v in kw["extent"])
        return cls(**kw)


def dbscan_labels(xy: ArrayLike, eps: float, min_samples: int) -> NDArray[np.int64]:
    """DBSCAN labels (-1 = noise) of 2-D points (n, 2), metres: scikit-learn's labels exactly.

    A point with at least ``min_samples`` points within ``eps`` (itself included) is a core
    point; clusters grow from core points in index order, and a border point reachable from
    two clusters joins the one found first — scikit-learn's order, so the numbering is its
    numbering too (a test compares them). Written here on scipy's k-d tree because importing
    ``sklearn.cluster`` took 0.8-2 s of a process's first relocalization, for a few hundred
    points that take a millisecond.
    """
    p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    n = p.shape[0]
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    from scipy.spatial import cKDTree

    neighbours = cKDTree(p).query_ball_point(p, r=float(eps))
    core = [len(nb) >= int(min_samples) for nb in neighbours]
    labels = [-1] * n
    label = 0
    for start in range(n):
        if labels[start] != -1 or not core[start]:
            continue
        stack = [start]
        while stack:
            i = stack.pop()
            if labels[i] != -1:
                continue
            labels[i] = label
            if core[i]:
                stack.extend(j for j in neighbours[i] if labels[j] == -1)
        label += 1
    return np.asarray(labels, dtype=np.int64)


def neighbour_counts(xy: ArrayLike, eps: float) -> NDArray[np.int64]:
    """Number of points within ``eps`` of each point, itself included (DBSCAN's count)."""
    p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    if p.shape[0] == 0:
        return np.zeros(0, dtype=np.int64)
    from scipy.spatial import cKDTree

    tree = cKDTree(p)
    counts = tree.query_ball_point(p, r=float(eps), return_length=True)
    return np.asarray(counts, dtype=np.int64)


def cluster_matches(
    xy: ArrayLike,
    query_idx: ArrayLike,
    distance: ArrayLike,
    eps: float = 0.9,
    min_samples: int = 15,
    lower_min_samples: bool = True,
    min_samples_floor: int = 1,
) -> ClusterResult:
    """Cluster matched positions with DBSCAN, with the thesis fallback.

    Args:
        xy: (m, 2) map-frame positions of the matched database images, metres.
        query_idx: (m,) query of each match; distance: (m,) its descriptor distance.
        eps: DBSCAN neighbourhood radius, metres (thesis 0.9).
        min_samples: DBSCAN core-point count, the point itself included (thesis 15).
        lower_min_samples: lower ``min_samples`` until a cluster exists (thesis).
        min_samples_floor: never go below this.

    Returns the labels and clusters ranked best first: most distinct queries, then most
    votes, then smallest mean descriptor distance.
    """
    p = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    qi = np.asarray(query_idx, dtype=np.int64).ravel()
    dist = np.asarray(distance, dtype=np.float64).ravel()
    if not (qi.size == dist.size == p.shape[0]):
        raise ValueError("xy, query_idx and distance must have one entry per match")
    if eps <= 0 or min_samples < 1 or min_samples_floor < 1:
        raise ValueError("eps must be > 0 and min_samples, min_samples_floor >= 1")
    used = int(min_samples)
    if lower_min_samples and p.shape[0] > 0:
        best = int(neighbour_counts(p, eps).max())
        used = max(min(used, best), min(int(min_samples_floor), used))
    labels = dbscan_labels(p, eps, used)
    clusters = []
    for lab in np.unique(labels[labels >= 0]):
        members = np.nonzero(labels == lab)[0].astype(np.int64)
        clusters.append(
            Cluster(
                label=int(lab),
                members=members,
                size=int(members.size),
                votes=int(members.size),
                queries=int(np.unique(qi[members]).size),
                mean_distance=float(dist[members].mean()),
                x=float(p[members, 0].mean()),
                y=float(p[members, 1].mean()),
            )
        )
    clusters.sort(key=lambda c: (-c.queries, -c.votes, c.mean_distance, c.label))
    return ClusterResult(labels, clusters, float(eps), int(min_samples), used)


def thesis_initial_pose(result: ClusterResult, db_yaw: ArrayLike) -> tuple[float, float, float] | None:
    """Thesis initial pose: centroid of the largest cluster and the circular mean of the
    matched database yaws (``db_yaw``: (m,) yaw of each match's database pose, radians).

    None when there is no cluster.
    """
    c = result.largest()
    if c is None:
        return None
    yaw = np.asarray(db_yaw, dtype=np.float64).ravel()
    return (c.x, c.y, circular_mean(yaw[c.members]))


def yaws_from_rotation(
    db_yaw: ArrayLike, odom_yaw_at_query: ArrayLike, odom_yaw_ref: float
) -> NDArray[np.float64]:
    """Robot yaw at the reference time implied by each match, radians in ``map``.

    During an in-place spin the camera looks where the robot looks, so a match of a query
    taken at ``t_query`` with a database image of yaw ``db_yaw`` says
    ``yaw(t_ref) = db_yaw - (odom_yaw(t_query) - odom_yaw(t_ref))`` (odometry yaw is
    accurate over one turn). All arguments in radians; arrays of one entry per match.
    """
    dby = np.asarray(db_yaw, dtype=np.float64)
    oq = np.asarray(odom_yaw_at_query, dtype=np.float64)
    return wrap_angle(dby - wrap_angle(oq - float(odom_yaw_ref)))


def yaw_from_rotation(
    db_yaw: ArrayLike, odom_yaw_at_query: ArrayLike, odom_yaw_ref: float, weights: ArrayLike | None = None
) -> float:
    """Circular mean of :func:`yaws_from_rotation` (optionally weighted), radians."""
    return circular_mean(yaws_from_rotation(db_yaw, odom_yaw_at_query, odom_yaw_ref), weights)


def hypotheses(result: ClusterResult, match_yaw: ArrayLike, top_k: int = 1) -> list[Hypothesis]:
    """The best ``top_k`` clusters as initial-pose hypotheses, weights ∝ votes (sum 1).

    ``match_yaw``: (m,) yaw implied by each match (:func:`yaws_from_rotation` in default
    mode, or the database yaws); the hypothesis yaw is its circular mean over the cluster
    and ``yaw_std`` its circular standard deviation.
    """
    yaw = np.asarray(match_yaw, dtype=np.float64).ravel()
    chosen = result.clusters[: max(0, int(top_k))]
    total = float(sum(c.votes for c in chosen))
    out = []
    for c in chosen:
        ys = yaw[c.members]
        out.append(
            Hypothesis(
                x=c.x,
                y=c.y,
                yaw=circular_mean(ys),
                weight=c.votes / total if total > 0 else 0.0,
                label=c.label,
                votes=c.votes,
                queries=c.queries,
                yaw_std=circular_std(ys),
            )
        )
    return out


def initial_pose_thesis(result: ClusterResult, matched_poses: ArrayLike) -> Hypothesis | None:
    """Thesis initial pose (centroid of the largest cluster, weight 1); ``matched_poses``:
    (m, 3) database pose of each match. None without a cluster."""
    mp = np.asarray(matched_poses, dtype=np.float64).reshape(-1, 3)
    c = result.largest()
    pose = thesis_initial_pose(result, mp[:, 2])
    if c is None or pose is None:
        return None
    return Hypothesis(
        x=pose[0], y=pose[1], yaw=pose[2], weight=1.0, label=c.label, votes=c.votes, queries=c.queries
    )


def hypotheses_default(
    result: ClusterResult,
    matched_poses: ArrayLike,
    odom_yaw_at_query: ArrayLike,
    odom_yaw_ref: float,
    top_k: int = 1,
) -> list[Hypothesis]:
    """Default-mode hypotheses: yaw from the rotation
    (:func:`yaws_from_rotation`), the best ``top_k`` clusters, weights ∝ votes.

    ``matched_poses``: (m, 3) database pose of each match; ``odom_yaw_at_query``: (m,)
    odometry yaw when each match's query was taken; ``odom_yaw_ref``: odometry yaw at the
    reference time the hypotheses refer to (radians).
    """
    mp = np.asarray(matched_poses, dtype=np.float64).reshape(-1, 3)
    yaw = yaws_from_rotation(mp[:, 2], odom_yaw_at_query, odom_yaw_ref)
    return hypotheses(result, yaw, top_k)
