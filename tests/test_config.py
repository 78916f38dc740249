from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import pytest

from vprtool.config import Config, load_config, write_effective_config
from vprtool.errors import ConfigError


def test_defaults_are_the_thesis_values() -> None:
    c = Config()
    assert (c.database.min_dist, c.database.min_yaw_deg) == (0.15, 10.0)
    assert c.model.backbone == "resnet50" and c.retrieval.metric == "euclidean" and c.retrieval.top_n == 5
    assert (c.cluster.eps, c.cluster.min_samples, c.cluster.lower_min_samples) == (0.9, 15, True)
    assert c.filter.particles == 1000 and c.filter.converge_score == 0.85


def test_named_configs_load() -> None:
    t = load_config("thesis")
    d = load_config("default")
    assert t.model.backbone == "resnet50" and t.cluster.mode == "thesis"
    assert d.model.backbone == "efficientnet-lite0" and d.cluster.mode == "default"


def test_layering_and_overrides(tmp_path: Path) -> None:
    f = tmp_path / "c.yaml"
    f.write_text("filter:\n  particles: 500\nretrieval:\n  top_n: 10\n")
    c = load_config(f, ["filter.particles=2000", "filter.alphas=[0.1, 0.1, 0.2, 0.2]", "query.start_s=null"])
    assert c.filter.particles == 2000 and c.retrieval.top_n == 10
    assert c.filter.alphas == [0.1, 0.1, 0.2, 0.2] and c.query.start_s is None
    assert load_config(None, ["filter.sigma_hit=1"]).filter.sigma_hit == 1.0


@pytest.mark.parametrize(
    "sets, needle",
    [
        (["filter.partcles=3"], "unknown config key 'filter.partcles'"),
        (["nosection.x=1"], "unknown config key 'nosection'"),
        (["filter.particles=many"], "expected an integer"),
        (["filter.kld=yes please"], "true or false"),
        (["filter"], "section.key=value"),
        (["filter=3"], "must be a mapping"),
    ],
)
def test_bad_overrides(sets: list[str], needle: str) -> None:
    with pytest.raises(ConfigError, match=needle):
        load_config(None, sets)


def test_unknown_key_in_file_and_missing_file(tmp_path: Path) -> None:
    f = tmp_path / "c.yaml"
    f.write_text("filter:\n  particels: 5\n")
    with pytest.raises(ConfigError, match="particels"):
        load_config(f)
    with pytest.raises(ConfigError, match="not found"):
        load_config(tmp_path / "nope.yaml")


def test_effective_config_round_trips(tmp_path: Path) -> None:
    c = load_config("default", ["filter.particles=1234"])
    p = write_effective_config(c, tmp_path / "run")
    assert load_config(p).to_dict() == c.to_dict()


@pytest.mark.parametrize(
    ("item", "needle"),
    [
        ("cluster.mode=bogus", "cluster.mode must be one of thesis, default"),
        ("filter.score_model=magic", "filter.score_model must be one of field, occlusion"),
        ("retrieval.metric=manhattan", "retrieval.metric must be one of euclidean, cosine"),
        ("detect.detector=guess", "detect.detector must be one of"),
    ],
)
def test_named_choices_are_checked_up_front(item: str, needle: str, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=needle):
        load_config("default", [item])
    bad = tmp_path / "bad.yaml"
    section, rest = item.split(".", 1)
    key, value = rest.split("=", 1)
    bad.write_text(f"{section}:\n  {key}: {value}\n")
    with pytest.raises(ConfigError, match=needle):
        load_config(bad)
    # every shipped config passes
    for name in ("default", "thesis"):
        load_config(name)


@pytest.mark.parametrize(
    ("item", "needle"),
    [
        ("filter.particles=0", "filter.particles = 0 is out of range: it must be >= 1"),
        ("filter.particles=-5", "filter.particles = -5 is out of range"),
        ("filter.beams=0", "filter.beams = 0 is out of range: it must be >= 1"),
        ("retrieval.top_n=0", "retrieval.top_n = 0 is out of range"),
        ("cluster.eps=-0.5", "cluster.eps = -0.5 is out of range: it must be > 0"),
        ("cluster.eps=0", "cluster.eps = 0.0 is out of range: it must be > 0"),
        ("filter.converge_score=1.5", "filter.converge_score = 1.5 is out of range: it must be in [0, 1]"),
        ("filter.sigma_hit=.nan", "filter.sigma_hit = nan is out of range"),
        ("filter.alphas=[0.2,0.2]", "filter.alphas = [0.2, 0.2]: it must be four numbers"),
        ("cluster.scan_yaw_step_deg=0", "cluster.scan_yaw_step_deg = 0.0 is out of range"),
        ("scanmatch.depth=13", "scanmatch.depth = 13 is out of range: it must be in [0, 12]"),
        ("scanmatch.keep=0", "scanmatch.keep = 0 is out of range: it must be >= 1"),
        ("scanmatch.voxel=0", "scanmatch.voxel = 0.0 is out of range: it must be > 0"),
        ("scanmatch.window=0.01", "scanmatch.window (0.01) must be >= scanmatch.margin (0.03)"),
    ],
)
def test_ranges_are_checked_at_load_with_key_value_and_range(item: str, needle: str, tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match=re.escape(needle)):
        load_config("default", [item])
    # the same value from a file is refused the same way
    section, rest = item.split(".", 1)
    key, value = rest.split("=", 1)
    bad = tmp_path / "bad.yaml"
    bad.write_text(f"{section}:\n  {key}: {value}\n")
    with pytest.raises(ConfigError, match=re.escape(needle)):
        load_config(bad)


def test_flag_values_go_through_the_same_checks() -> None:
    c = load_config("default", ["filter.particles=500"], values={"query.start_s": 3.5, "query.end_s": None})
    assert c.query.start_s == 3.5 and c.query.end_s is None and c.filter.particles == 500
    with pytest.raises(ConfigError, match="eval.success_dist = -1.0 is out of range"):
        load_config("default", values={"eval.success_dist": -1.0})
    with pytest.raises(ConfigError, match="detect.detector must be one of"):
        load_config("default", values={"detect.detector": "nope"})
    with pytest.raises(ConfigError, match="unknown config key 'query.strat_s'"):
        load_config("default", values={"query.strat_s": 1.0})


def test_make_filter_takes_every_matching_filter_key() -> None:
    """Sections map onto constructor arguments by name: a changed key reaches the filter."""
    import numpy as np

    from vprtool.core.grid import OccupancyGrid
    from vprtool.pipeline.filtering import make_filter

    c = load_config(
        "default",
        [
            "filter.sigma_hit=0.33",
            "filter.laser_max_range=7.5",
            "filter.beam_skip_threshold=0.42",
            "filter.pf_z=0.9",
        ],
    )
    pf = make_filter(OccupancyGrid(np.zeros((20, 20), dtype=np.int16), 0.1), c.filter, (0.1, 0.0, 3.0))
    assert pf.sensor.sigma_hit == 0.33 and pf.sensor.max_range == 7.5
    assert pf.beam_skip_threshold == 0.42 and pf.pf_z == 0.9
    assert pf.score_model == c.filter.score_model and pf.alphas == tuple(c.filter.alphas)


def test_a_number_in_e_notation_without_a_dot_is_a_number():
    """YAML 1.1 reads ``1e-6`` as a string; ``--set filter.mode_min_mass=1e-6`` must work."""
    cfg = load_config("default", ["filter.mode_min_mass=1e-6", "filter.pf_err=5e-2"])
    assert cfg.filter.mode_min_mass == 1e-6 and cfg.filter.pf_err == 0.05
    with pytest.raises(ConfigError, match="expected a number"):
        load_config("default", ["filter.pf_err=fast"])


def test_section_kwargs_maps_a_section_onto_the_arguments_it_configures() -> None:
    import inspect

    from vprtool.config import Config, section_kwargs
    from vprtool.core.outcome import decide

    def f(a: int, *, margin: float = 0.0, laser: float = 0.0, pose: tuple[float, ...] = ()) -> None: ...

    @dataclass
    class S:
        margin: float = 0.5
        laser_max_range: float = 12.0
        pose: list[float] = field(default_factory=lambda: [1.0, 2.0])
        unrelated: int = 3

    assert section_kwargs(f, S(), {"laser_max_range": "laser"}) == {
        "margin": 0.5,
        "laser": 12.0,
        "pose": (1.0, 2.0),
    }
    assert section_kwargs(f, S()) == {"margin": 0.5, "pose": (1.0, 2.0)}
    # the judge hands decide every outcome setting it takes: all of decide's thresholds but the
    # two separations (the config keeps degrees) are outcome keys of the same name
    o = Config().outcome
    got = section_kwargs(decide, o)
    params = set(inspect.signature(decide).parameters) - {
        "candidates",
        "min_separation_m",
        "min_separation_rad",
    }
    assert set(got) == params
    assert got["weak_margin"] == o.weak_margin and got["beam_min"] == o.beam_min
