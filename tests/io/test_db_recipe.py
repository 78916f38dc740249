"""Database recipes and the --out rule of build-db (vprtool.io.db_recipe)."""

from __future__ import annotations

from pathlib import Path

import pytest

from vprtool.config import load_config
from vprtool.errors import DatabaseError
from vprtool.io.db_recipe import check_output, recipe


def test_recipe_names_what_makes_two_databases_the_same(tmp_path: Path) -> None:
    cfg = load_config("default", ["database.min_dist=0.3"])
    r = recipe(tmp_path / "bag", cfg)
    assert r["source_bag"] == str((tmp_path / "bag").resolve())
    assert r["database"]["min_dist"] == 0.3 and r["model"]["backbone"] == cfg.model.backbone
    assert "pooling" not in r["model"]  # the default pooling keeps older recipes equal
    gem = recipe(tmp_path / "bag", load_config("default", ["model.pooling=gem"]))
    assert gem["model"]["pooling"].startswith("gem p=")


def test_check_output_refuses_other_contents_unless_forced(tmp_path: Path) -> None:
    r = recipe(tmp_path / "bag", load_config("default"))
    assert check_output(tmp_path / "new", r, force=False) is False  # nothing there: a fresh build
    (tmp_path / "empty").mkdir()
    assert check_output(tmp_path / "empty", r, force=False) is True
    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "notes.txt").write_text("x")
    with pytest.raises(DatabaseError, match="is not a vprtool database.*--force"):
        check_output(junk, r, force=False)
    assert check_output(junk, r, force=True) is True


def test_check_output_names_what_differs_and_accepts_the_same_recipe(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import vprtool.io.db_recipe as dr

    r = recipe(tmp_path / "bag", load_config("default"))
    other = tmp_path / "db"
    other.mkdir()
    (other / "meta.json").write_text("{}")
    stored = {"recipe": {**r, "source_bag": "/elsewhere"}}
    monkeypatch.setattr(dr, "read_meta", lambda out: stored)
    with pytest.raises(DatabaseError, match=r"differs in: source_bag\)"):
        check_output(other, r, force=False)
    stored["recipe"] = dict(r)
    assert check_output(other, r, force=False) is True  # the same recipe may be rebuilt
