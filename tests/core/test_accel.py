"""The optional numba kernels and the numpy code agree, and both meet the brute-force references."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.core import test_motion, test_particle_filter, test_sensor
from vprtool.core import _accel
from vprtool.core.grid import OccupancyGrid
from vprtool.core.motion import sample_motion_odometry
from vprtool.core.sensor import LikelihoodField


@pytest.fixture(params=["numpy", "numba"])
def path(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    if request.param == "numba" and not _accel.ENABLED:
        pytest.skip("numba is not installed (pip extra 'fast'); the numpy path is tested")
    monkeypatch.setattr(_accel, "ENABLED", request.param == "numba")
    return str(request.param)


def test_sensor_model_meets_the_brute_force_loop_on_both_paths(path: str) -> None:
    test_sensor.test_log_likelihood_equals_brute_force_loop()
    test_sensor.test_map_origin_rotation_is_honoured()
    test_sensor.test_few_pose_path_and_far_endpoints_agree_with_the_batch_path()
    test_sensor.test_convergence_score_separates_localised_from_kidnapped()


def test_motion_model_statistics_on_both_paths(path: str) -> None:
    test_motion.test_sample_statistics_match_the_alphas()
    test_motion.test_backwards_motion_is_not_a_half_turn()
    test_motion.test_pure_rotation_and_no_motion()
    test_motion.test_reproducible_with_seed()


def test_the_filter_converges_on_both_paths(path: str) -> None:
    test_particle_filter.test_global_initialisation_converges_on_a_small_map()


def test_the_two_paths_give_the_same_numbers(monkeypatch: pytest.MonkeyPatch) -> None:
    if not _accel.ENABLED:
        pytest.skip("numba is not installed (pip extra 'fast')")
    d = np.zeros((90, 140), dtype=np.int16)
    d[0, :] = d[-1, :] = d[:, 0] = d[:, -1] = 100
    d[30:50, 60:70] = 100
    grid = OccupancyGrid(d, 0.05, (-2.0, 1.0, 0.4))  # rotated origin: the general branch
    lf = LikelihoodField(grid, beams=45, laser_pose=(0.1, 0.0, 0.05))
    rng = np.random.default_rng(8)
    angles = np.linspace(-math.pi, math.pi, 360, endpoint=False)
    beams = lf.select_beams(rng.uniform(0.2, 14.0, 360), angles)  # some endpoints beyond the padding
    poses = np.column_stack([rng.uniform(-4, 6, 500), rng.uniform(-1, 7, 500), rng.uniform(-4, 4, 500)])
    fast = lf.log_likelihood(poses, beams)
    monkeypatch.setattr(_accel, "ENABLED", False)
    slow = lf.log_likelihood(poses, beams)
    # float64 vs float32 affine maps: a rare endpoint on a cell edge may pick its neighbour
    close = np.isclose(fast, slow, rtol=1e-6, atol=1e-4)
    assert close.mean() > 0.97
    np.testing.assert_allclose(fast, slow, rtol=0.02)
    # the motion model: the same draws give the same particles
    p = np.column_stack([rng.uniform(0, 5, 300), rng.uniform(0, 5, 300), rng.uniform(-3.1, 3.1, 300)])
    a = sample_motion_odometry(p, (0, 0, 0), (0.3, 0.1, 0.4), (0.2, 0.2, 0.2, 0.2), np.random.default_rng(1))
    monkeypatch.setattr(_accel, "ENABLED", True)
    b = sample_motion_odometry(p, (0, 0, 0), (0.3, 0.1, 0.4), (0.2, 0.2, 0.2, 0.2), np.random.default_rng(1))
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)
    assert np.all(np.abs(b[:, 2]) <= math.pi)


@pytest.mark.parametrize("n", [1, 999, 5003])
def test_a_large_search_spread_over_threads_gives_the_same_bits(
    monkeypatch: pytest.MonkeyPatch, n: int
) -> None:
    if not _accel.ENABLED:
        pytest.skip("numba is not installed (pip extra 'fast')")
    d = np.zeros((90, 140), dtype=np.int16)
    d[0, :] = d[-1, :] = d[:, 0] = d[:, -1] = 100
    d[30:50, 60:70] = 100
    grid = OccupancyGrid(d, 0.05, (-2.0, 1.0, 0.4))
    lf = LikelihoodField(grid, beams=45, laser_pose=(0.1, 0.0, 0.05))
    rng = np.random.default_rng(9)
    angles = np.linspace(-math.pi, math.pi, 360, endpoint=False)
    beams = lf.select_beams(rng.uniform(0.2, 14.0, 360), angles)
    poses = np.column_stack([rng.uniform(-4, 6, n), rng.uniform(-1, 7, n), rng.uniform(-4, 4, n)])
    one = lf.log_likelihood(poses, beams)
    calls: list[tuple[int, int]] = []
    real = _accel.lookup_sum

    def spy(p: np.ndarray, *rest: object) -> None:
        calls.append((p.shape[0], id(p)))
        real(p, *rest)

    monkeypatch.setattr(_accel, "PART_MIN", 100)
    monkeypatch.setattr(_accel, "threads", lambda: 4)
    monkeypatch.setattr(_accel, "lookup_sum", spy)
    parts = lf.log_likelihood(poses, beams)
    assert len(calls) == min(4, n // 100) or (n < 200 and len(calls) == 1)
    assert sum(c[0] for c in calls) == n
    np.testing.assert_array_equal(parts, one)  # bit for bit, whichever part a pose lands in


def test_in_parts_covers_the_range_once() -> None:
    seen: list[tuple[int, int]] = []
    _accel.in_parts(lambda a, b: seen.append((a, b)), 10)
    assert seen == [(0, 10)]  # small: on this thread, in one call
    assert _accel.threads() >= 1


def test_no_two_compiled_kernels_share_one_python_function() -> None:
    """numba's on-disk cache keys a kernel by its Python function (name, line, signature), not
    by its options: a serial and a parallel kernel compiled from one function share the cache
    entry, and whichever compiles first stands in for both in every later process. That once
    left the look-alike search on one core (2x slower on 2 cores). One function, one kernel."""
    if not _accel.ENABLED:
        pytest.skip("numba is not installed (pip extra 'fast')")
    import importlib
    import pkgutil

    import vprtool.core

    kernels: dict[int, dict[int, str]] = {}  # Python function -> its dispatchers (where found)
    for info in pkgutil.iter_modules(vprtool.core.__path__):
        mod = importlib.import_module(f"vprtool.core.{info.name}")
        for name, obj in vars(mod).items():
            fn = getattr(obj, "py_func", None)
            if fn is not None and hasattr(obj, "targetoptions"):
                kernels.setdefault(id(fn), {}).setdefault(id(obj), f"{info.name}.{name}")
    assert any("globalmatch._bounds_nb" in d.values() for d in kernels.values())
    shared = [sorted(d.values()) for d in kernels.values() if len(d) > 1]
    assert not shared, f"compiled from one Python function each: {shared}"
