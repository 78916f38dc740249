from __future__ import annotations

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
