"""`vprtool sim` end to end: files, bags read back by rosbags, mcap and our readers, TF, ground
truth in the Vicon frame, static vs dynamic, byte-identical output for one seed."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from vprtool.config import SimConfig
from vprtool.core.geometry import angle_diff, se2_compose
from vprtool.errors import SimError, TfError
from vprtool.io.bags import open_bag
from vprtool.io.groundtruth import read_trajectory
from vprtool.io.maps import load_map
from vprtool.pipeline.sim import simulate
from vprtool.sim.world import RouteParams

SHORT = RouteParams(spacing=4.0, spin_every=2, max_waypoints=3)


def _cfg(**kw: object) -> SimConfig:
    base = {"world": "lab", "trials": 2, "env": "both", "image_width": 64, "image_height": 48}
    base.update(kw)
    return SimConfig(**base)  # type: ignore[arg-type]


@pytest.fixture(scope="module")
def sim_set(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sim") / "lab"
    stages: list[str] = []
    res = simulate(out, _cfg(), seed=3, progress=lambda s, d, t: stages.append(s), route=SHORT)
    assert res.manifest == out / "manifest.json"
    assert {"world", "mapping", "map", "trials", "done"} <= set(stages)
    assert len(res.trials) == 4 and "mapping" in res.summary()
    return out


def _manifest(d: Path) -> dict:
    return json.loads((d / "manifest.json").read_text())


def test_manifest_and_files(sim_set: Path) -> None:
    m = _manifest(sim_set)
    assert m["world"] == "lab" and m["seed"] == 3 and m["map"] == "map.yaml"
    assert set(m["mapping"]) >= {"name", "bag", "gt"}
    assert [t["env"] for t in m["trials"]] == ["static", "dynamic", "static", "dynamic"]
    for t in m["trials"]:
        assert set(t) >= {"name", "env", "bag", "gt", "kidnap_pose", "kidnap_time_s"}
        assert set(t["kidnap_pose"]) == {"x", "y", "yaw"}
        assert (sim_set / t["bag"]).exists() and (sim_set / t["gt"]).exists()
    # Same position for static and dynamic of one index.
    assert m["trials"][0]["kidnap_pose"] == m["trials"][1]["kidnap_pose"]
    assert "vicon_to_map" not in json.dumps(m)
    assert (sim_set / "truth" / "vicon_to_map.json").exists()
    grid = load_map(sim_set / m["map"])
    f = grid.fractions()
    assert f["free"] > 0.2 and 0.01 < f["occupied"] < 0.2
    # Kidnap positions are free in the saved map and at least 0.5 m from walls (truth).
    truth = load_map(sim_set / "truth" / "world_static.yaml")
    for t in m["trials"]:
        p = np.array([t["kidnap_pose"]["x"], t["kidnap_pose"]["y"]])
        assert grid.is_free(p) and truth.distance_at(p, 2.0) >= 0.45


def test_bags_read_back_with_rosbags_mcap_and_ours(sim_set: Path) -> None:
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    m = _manifest(sim_set)
    for run in [m["mapping"]] + m["trials"][:2]:
        bag = sim_set / run["bag"]
        with open_bag(bag) as ours:
            counts = {k: v.count for k, v in ours.topics.items()}
            n_ours = sum(1 for _ in ours.messages(list(ours.topics)))
        assert set(counts) == {"/scan", "/odom", "/tf", "/tf_static", "/camera/color/image_raw/compressed"}
        with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as r:
            n = 0
            for conn, _, raw in r.messages():
                r.deserialize(raw, conn.msgtype)
                n += 1
        assert n == n_ours == sum(counts.values())
        with open(next(bag.glob("*.mcap")), "rb") as fh:
            assert sum(1 for _ in make_reader(fh).iter_messages()) == n


def test_sensor_messages(sim_set: Path) -> None:
    m = _manifest(sim_set)
    t = m["trials"][0]
    with open_bag(sim_set / t["bag"]) as b:
        scans = [msg for _, _, msg in b.messages(["/scan"])]
        odom = [msg for _, _, msg in b.messages(["/odom"])]
        imgs = [msg for _, _, msg in b.messages(["/camera/color/image_raw/compressed"])]
        dur = b.duration_s
    s = scans[0]
    assert s.frame_id == "laser" and s.ranges.size == 360
    # LaserScan fields are float32.
    assert s.angle_increment == pytest.approx(np.radians(1.0), rel=1e-6)
    assert s.range_min == pytest.approx(0.15, rel=1e-6) and s.range_max == pytest.approx(12.0, rel=1e-6)
    assert s.time_increment * 360 == pytest.approx(1 / 5.5, rel=1e-6)
    r = np.concatenate([q.ranges for q in scans])
    fin = np.isfinite(r)
    assert 0.0 < 1 - fin.mean() < 0.2 and r[fin].min() >= 0.15 and r[fin].max() <= 12.0
    assert len(scans) / dur == pytest.approx(5.5, rel=0.08)
    assert len(odom) / dur == pytest.approx(20.0, rel=0.05)
    assert len(imgs) / dur == pytest.approx(2.5, rel=0.1)
    assert imgs[0].rgb.shape == (48, 64, 3) and imgs[0].frame_id == "camera"
    # The robot spins at 1 rad/s: odometry yaw rate during the spin, no jump anywhere.
    wz = np.array([o.wz for o in odom])
    tt = np.array([o.t_ns for o in odom]) - odom[0].t_ns
    spin = (tt > (t["spin_start_s"] + 1.0) * 1e9) & (tt < (t["spin_end_s"] - 1.0) * 1e9)
    assert np.median(wz[spin]) == pytest.approx(1.0, abs=0.05)
    xy = np.array([[o.x, o.y] for o in odom])
    assert np.hypot(*np.diff(xy, axis=0).T).max() < 0.05
    assert odom[0].frame_id == "odom" and odom[0].child_frame_id == "base_link"


def test_tf_map_to_base_in_mapping_only(sim_set: Path) -> None:
    m = _manifest(sim_set)
    truth = read_trajectory(sim_set / "truth" / "trajectories" / "mapping.csv")
    with open_bag(sim_set / m["mapping"]["bag"]) as b:
        tf = b.read_tf()
        times = [t for _, t, _ in b.messages(["/camera/color/image_raw/compressed"])]
    est = np.array([tf.lookup("map", "base_link", t) for t in times])
    ref = truth.interpolate(times)
    assert np.hypot(*(est[:, :2] - ref[:, :2]).T).max() < 0.1
    assert np.degrees(np.abs(angle_diff(est[:, 2], ref[:, 2]))).max() < 2.0
    np.testing.assert_allclose(tf.lookup("base_link", "laser", times[0])[:2], [-0.05, 0.0])
    np.testing.assert_allclose(tf.lookup("base_link", "camera", times[0])[:2], [0.12, 0.0])
    with open_bag(sim_set / m["trials"][0]["bag"]) as b:
        tf = b.read_tf()
        t0 = b.start_ns + 10**9
        tf.lookup("odom", "base_link", t0)
        with pytest.raises(TfError):
            tf.lookup("map", "base_link", t0)


def test_ground_truth_is_the_true_trajectory_in_the_vicon_frame(sim_set: Path) -> None:
    m = _manifest(sim_set)
    cal = json.loads((sim_set / "truth" / "vicon_to_map.json").read_text())
    t_vm = np.array([cal["x"], cal["y"], cal["yaw"]])
    for run in [m["mapping"], m["trials"][1]]:
        gt = read_trajectory(sim_set / run["gt"])
        truth = read_trajectory(sim_set / "truth" / "trajectories" / f"{run['name']}.csv")
        assert np.all(np.diff(gt.t_ns) == 10_000_000)  # 100 Hz
        np.testing.assert_array_equal(gt.t_ns[::5], truth.t_ns)
        ref = truth.interpolate(gt.t_ns, tolerance_ns=50_000_000)
        in_map = se2_compose(t_vm, gt.poses)
        err = np.hypot(*(in_map[:, :2] - ref[:, :2]).T)
        assert err.max() < 0.006 and 0.0003 < err.mean() < 0.003  # millimetre noise
        assert np.degrees(np.abs(angle_diff(in_map[:, 2], ref[:, 2]))).max() < 0.6
        # Not the map frame: without calibration the poses are far off.
        assert np.hypot(*(gt.poses[:, :2] - ref[:, :2]).T).mean() > 0.1 or abs(cal["yaw"]) > 0.1
        with open_bag(sim_set / run["bag"]) as b:
            assert gt.start_ns < b.start_ns and gt.end_ns > b.end_ns


def test_static_and_dynamic_differ_where_they_should(sim_set: Path) -> None:
    m = _manifest(sim_set)
    st, dy = m["trials"][0], m["trials"][1]
    data = {}
    for t in (st, dy):
        with open_bag(sim_set / t["bag"]) as b:
            data[t["env"]] = (
                np.array([[o.x, o.y, o.yaw] for _, _, o in b.messages(["/odom"])]),
                np.array([s.ranges for _, _, s in b.messages(["/scan"])]),
                np.array(
                    [
                        i.rgb.astype(float).mean()
                        for _, _, i in b.messages(["/camera/color/image_raw/compressed"])
                    ]
                ),
            )
    # Same motion and the same sensor noise: odometry is identical ...
    np.testing.assert_array_equal(data["static"][0], data["dynamic"][0])
    # ... scans differ only on a minority of beams (moved furniture, people) ...
    a, b = data["static"][1], data["dynamic"][1]
    diff = ~((a == b) | (np.isinf(a) & np.isinf(b)))
    assert 0.005 < diff.mean() < 0.4
    # ... and the light changed, so the images differ in brightness (a person right in front
    # of the camera can cancel that out in a frame or two).
    ratio = data["dynamic"][2] / data["static"][2]
    assert np.median(np.abs(ratio - 1.0)) > 0.15 and np.mean(np.abs(ratio - 1.0) > 0.05) > 0.9
    world = json.loads((sim_set / "truth" / "world.json").read_text())
    assert world["moved"] and world["people"][dy["name"]]


def test_same_seed_byte_identical_other_seed_not(tmp_path: Path) -> None:
    tiny = RouteParams(spacing=4.0, spin_every=1, max_waypoints=1)
    cfg = _cfg(trials=1, env="both")
    for name in ("a", "b"):
        simulate(tmp_path / name, cfg, seed=3, route=tiny)
    simulate(tmp_path / "c", cfg, seed=4, route=tiny)

    def digest(d: Path) -> dict[str, str]:
        return {
            str(p.relative_to(d)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(d.rglob("*"))
            if p.is_file()
        }

    a, b, c = (digest(tmp_path / n) for n in "abc")
    assert a == b  # every file, bags included
    assert len(a) > 15
    assert c["map.pgm"] != a["map.pgm"] and c["manifest.json"] != a["manifest.json"]


@pytest.mark.parametrize("fmt", ["sqlite3", "ros1"])
def test_other_formats_and_vicon_tracker_ground_truth(tmp_path: Path, fmt: str) -> None:
    from rosbags.highlevel import AnyReader

    out = tmp_path / fmt
    cfg = _cfg(trials=1, env="static", format=fmt, gt_format="vicon-tracker")
    simulate(out, cfg, seed=5, route=RouteParams(4.0, 0, 0.45, 1), raw_images=fmt == "sqlite3")
    m = _manifest(out)
    bag = out / m["trials"][0]["bag"]
    assert bag.suffix == (".bag" if fmt == "ros1" else "")
    with open_bag(bag) as b:
        assert b.storage == ("rosbag1" if fmt == "ros1" else "sqlite3")
        n = sum(v.count for v in b.topics.values())
    with AnyReader([bag]) as r:
        assert sum(1 for _ in r.messages()) == n
    if fmt == "sqlite3":  # raw sensor_msgs/Image next to the JPEGs, same pixels up to JPEG loss
        with open_bag(bag) as b:
            assert b.topics["/camera/color/image_raw"].msgtype == "sensor_msgs/msg/Image"
            raw = next(m for _, _, m in b.messages(["/camera/color/image_raw"]))
            jpg = next(m for _, _, m in b.messages(["/camera/color/image_raw/compressed"]))
        assert raw.rgb.shape == (48, 64, 3) and np.abs(raw.rgb.astype(float) - jpg.rgb).mean() < 6.0
    gt_path = out / m["trials"][0]["gt"]
    assert gt_path.read_text().startswith("Objects\n100\n")
    assert (gt_path.parent / (gt_path.name + ".start.json")).exists()
    gt = read_trajectory(gt_path)
    cal = json.loads((out / "truth" / "vicon_to_map.json").read_text())
    truth = read_trajectory(out / "truth" / "trajectories" / f"{m['trials'][0]['name']}.csv")
    in_map = se2_compose(np.array([cal["x"], cal["y"], cal["yaw"]]), gt.poses)
    np.testing.assert_array_equal(gt.t_ns[::5], truth.t_ns)
    ref = truth.interpolate(gt.t_ns, tolerance_ns=50_000_000)
    assert np.hypot(*(in_map[:, :2] - ref[:, :2]).T).max() < 0.006


def test_bad_settings_write_nothing(tmp_path: Path) -> None:
    with pytest.raises(SimError, match="env"):
        simulate(tmp_path / "a", _cfg(env="windy"), seed=1)
    with pytest.raises(SimError, match="format"):
        simulate(tmp_path / "a", _cfg(format="zip"), seed=1)
    with pytest.raises(SimError, match="unknown world"):
        simulate(tmp_path / "a", _cfg(world="mars"), seed=1)
    assert not (tmp_path / "a").exists()
    full = tmp_path / "full"
    full.mkdir()
    (full / "x").write_text("keep me")
    with pytest.raises(SimError, match="not empty"):
        simulate(full, _cfg(), seed=1)
    assert (full / "x").read_text() == "keep me"


def test_procedural_trials_name_their_room(tmp_path: Path, sim_set: Path) -> None:
    from vprtool.sim.worlds import make_world

    out = tmp_path / "proc"
    simulate(
        out, _cfg(world="procedural", trials=3, env="static"), seed=1, route=RouteParams(4.0, 0, 0.45, 1)
    )
    m = _manifest(out)
    world = make_world("procedural", np.random.default_rng(np.random.SeedSequence(1).spawn(6)[0]))
    rooms = {p.id: p for p in world.places}
    seen = set()
    for t in m["trials"]:
        place = t["place"]
        p = rooms[place["room_id"]]
        k = t["kidnap_pose"]
        assert p.contains(np.array([k["x"], k["y"]]))[0] and p.kind != "corridor"
        assert place["twin_of"] == list(p.twin_of) and place["kind"] == p.kind
        seen.add(p.id)
    assert len(seen) == 3  # three positions, three rooms
    assert all("place" not in t for t in _manifest(sim_set)["trials"])  # worlds without rooms


def test_kidnap_scenario_drives_is_kidnapped_and_spins(tmp_path: Path) -> None:
    tiny = RouteParams(spacing=4.0, spin_every=1, max_waypoints=1)
    res = simulate(tmp_path / "k", _cfg(trials=1, env="static"), seed=3, route=tiny, scenario="kidnap")
    man = json.loads(res.manifest.read_text())
    (tr,) = man["trials"]
    assert tr["name"] == "kidnap_01_static" and tr["kidnap_time_s"] == 8.0
    assert 8.0 + 2.0 < tr["spin_start_s"] < tr["spin_end_s"] and man["scenario"] == "kidnap"
    truth = read_trajectory(
        tmp_path / "k" / "truth" / "trajectories" / "kidnap_01_static.csv", frame_id="map"
    )
    with open_bag(tmp_path / "k" / tr["bag"]) as bag:
        bag_start = bag.start_ns
    rel = (truth.t_ns - bag_start) * 1e-9  # seconds from the bag's first message, like the manifest
    steps = np.hypot(*np.diff(truth.poses[:, :2], axis=0).T)
    jump = int(np.argmax(steps))
    assert steps[jump] >= 3.0 and abs(rel[jump + 1] - 8.0) < 0.06
    k = tr["kidnap_pose"]
    np.testing.assert_allclose(truth.poses[jump + 1, :2], [k["x"], k["y"]], atol=1e-6)
    with open_bag(tmp_path / "k" / tr["bag"]) as bag:
        tf = bag.read_tf()
        od = np.array([m.pose for _, _, m in bag.messages("/odom")])
        start = bag.start_ns
    # starts localised (one map->odom), and the odometry never jumps
    t_first = int(np.searchsorted(truth.t_ns, start))
    np.testing.assert_allclose(tf.lookup("map", "base_link", start)[:2], truth.poses[t_first, :2], atol=0.05)
    assert np.hypot(*np.diff(od[:, :2], axis=0).T).max() < 0.05
    with pytest.raises(SimError, match="scenario"):
        simulate(tmp_path / "bad", _cfg(trials=1), seed=3, route=tiny, scenario="teleport")


def test_force_replaces_a_data_set_and_the_config_is_written_inside_it(tmp_path: Path) -> None:
    from vprtool.config import load_config

    out = tmp_path / "set"
    cfg = load_config("default")
    simulate(out, _cfg(trials=1, env="static"), seed=5, route=SHORT, full_config=cfg)
    assert (out / "config.yaml").exists() and (out / "manifest.json").exists()
    (out / "stray.txt").write_text("from before")
    with pytest.raises(SimError, match="--force"):
        simulate(out, _cfg(trials=1, env="static"), seed=5, route=SHORT)
    assert (out / "stray.txt").exists()
    simulate(out, _cfg(trials=1, env="static"), seed=5, route=SHORT, overwrite=True, full_config=cfg)
    assert not (out / "stray.txt").exists() and (out / "config.yaml").exists()
