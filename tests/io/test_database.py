"""Database folders: atomic write, checked load, float16, info, sparsify, embedding cache."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from vprtool.errors import DatabaseError, RunError
from vprtool.io.database import (
    DatabaseWriter,
    EmbeddingCache,
    cache_dir_for,
    database_info,
    image_bytes_and_ext,
    load_database,
    save_database,
    sparsify_database,
)


def _jpeg(rgb: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    assert ok
    return buf.tobytes()


def _make(
    tmp: Path, n: int = 12, dim: int = 8, dtype: str = "float32", name: str = "db"
) -> tuple[Path, dict]:
    rng = np.random.default_rng(0)
    # A 1-D walk along x in 5 cm steps, turning 4 degrees per frame.
    poses = np.column_stack(
        [np.arange(n) * 0.05, np.full(n, 1.0), np.angle(np.exp(1j * np.deg2rad(4.0 * np.arange(n))))]
    )
    t_ns = [1_700_000_000_000_000_000 + i * 200_000_000 for i in range(n)]
    imgs = [(_jpeg(rng.integers(0, 256, (12, 16, 3), dtype=np.uint8)), "jpg") for _ in range(n)]
    desc = rng.normal(size=(n, dim)).astype(np.float32)
    meta = {
        "backbone": "test",
        "weights_sha256": "ab" * 32,
        "thresholds": {"min_dist": 0.0, "min_yaw_deg": 0.0},
    }
    out = save_database(tmp / name, poses, t_ns, imgs, desc, meta, dtype=dtype)
    return out, {"poses": poses, "t_ns": t_ns, "imgs": imgs, "desc": desc}


def test_round_trip(tmp_path: Path) -> None:
    path, src = _make(tmp_path)
    db = load_database(path)
    assert db.n == 12 and db.dim == 8
    assert np.array_equal(db.poses, src["poses"])  # repr() floats: exact
    assert db.t_ns.tolist() == src["t_ns"] and db.ids.tolist() == list(range(12))
    assert db.images[3] == "000003.jpg" and db.image_path(3).read_bytes() == src["imgs"][3][0]
    assert np.array_equal(db.descriptors, src["desc"]) and db.descriptors.dtype == np.float32
    assert db.meta["backbone"] == "test" and db.meta["dim"] == 8 and db.meta["dtype"] == "float32"
    assert db.meta["vprtool_version"] and db.meta["created"]
    header = (path / "poses.csv").read_text().splitlines()[0]
    assert header == "id,t_ns,x,y,yaw,image"
    assert db.read_rgb(0).shape == (12, 16, 3)
    assert not any(p.name.endswith(".partial") for p in tmp_path.iterdir())


def test_float16_halves_descriptor_bytes(tmp_path: Path) -> None:
    p32, _ = _make(tmp_path, n=50, dim=256, name="a")
    p16, src = _make(tmp_path, n=50, dim=256, dtype="float16", name="b")
    s32 = (p32 / "descriptors.npy").stat().st_size
    s16 = (p16 / "descriptors.npy").stat().st_size
    header = 128  # npy v1 header for these shapes
    assert s32 - header == 50 * 256 * 4 and s16 - header == 50 * 256 * 2
    db = load_database(p16)
    assert db.descriptors.dtype == np.float16 and db.meta["dtype"] == "float16"
    np.testing.assert_allclose(db.descriptors.astype(np.float32), src["desc"], rtol=1e-3, atol=1e-3)


def test_interrupted_write_leaves_nothing(tmp_path: Path) -> None:
    target = tmp_path / "db"
    with pytest.raises(RuntimeError, match="boom"), DatabaseWriter(target) as w:
        w.add(0, (0.0, 0.0, 0.0), b"\xff\xd8\xff", "jpg")
        raise RuntimeError("boom")
    assert not target.exists() and list(tmp_path.iterdir()) == []
    with pytest.raises(DatabaseError, match="without finish"), DatabaseWriter(target) as w:
        w.add(0, (0.0, 0.0, 0.0), b"\xff\xd8\xff", "jpg")
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(DatabaseError, match="does not exist"):
        load_database(target)


def test_existing_target_needs_overwrite(tmp_path: Path) -> None:
    path, src = _make(tmp_path)
    with pytest.raises(RunError, match="already holds files"):
        save_database(path, src["poses"], src["t_ns"], src["imgs"], src["desc"], {})
    save_database(
        path, src["poses"][:2], src["t_ns"][:2], src["imgs"][:2], src["desc"][:2], {}, overwrite=True
    )
    assert load_database(path).n == 2


@pytest.mark.parametrize(
    "damage, match",
    [
        (lambda p: (p / "descriptors.npy").unlink(), r"incomplete \(missing descriptors.npy\)"),
        (lambda p: (p / "meta.json").unlink(), r"incomplete \(missing meta.json\)"),
        (
            lambda p: np.save(p / "descriptors.npy", np.zeros((11, 8), np.float32)),
            "12 rows in poses.csv but 11 descriptors",
        ),
        (lambda p: np.save(p / "descriptors.npy", np.zeros((12, 9), np.float32)), "meta.json says dim 8"),
        (lambda p: np.save(p / "descriptors.npy", np.zeros(12, np.float32)), "must be 2-D"),
        (lambda p: (p / "images" / "000005.jpg").unlink(), "lacks 1 image files"),
        (lambda p: (p / "meta.json").write_text("{not json"), "not JSON"),
        (
            lambda p: (p / "meta.json").write_text(json.dumps({"format": "other"})),
            "not a vprtool image database",
        ),
        (lambda p: (p / "poses.csv").write_text("a,b\n"), "header must be id,t_ns,x,y,yaw,image"),
        (
            lambda p: (p / "poses.csv").write_text("id,t_ns,x,y,yaw,image\n0,1,2,three,4,x.jpg\n"),
            "line 2: expected id,t_ns,x,y,yaw,image",
        ),
    ],
)
def test_broken_folders_are_database_errors(tmp_path: Path, damage, match: str) -> None:
    path, _ = _make(tmp_path)
    damage(path)
    with pytest.raises(DatabaseError, match=match):
        load_database(path)


def test_info(tmp_path: Path) -> None:
    path, _ = _make(tmp_path)
    info = database_info(path)
    assert info.n == 12 and info.dim == 8 and info.backbone == "test" and info.dtype == "float32"
    assert info.extent_x == pytest.approx((0.0, 0.55)) and info.extent_y == pytest.approx((1.0, 1.0))
    assert info.path_length_m == pytest.approx(0.55)
    assert (info.t_end_ns - info.t_start_ns) == 11 * 200_000_000
    rows = dict(info.summary_rows())
    assert rows["frames"] == "12" and "8-D" in rows["backbone"]


def test_sparsify_database(tmp_path: Path) -> None:
    path, src = _make(tmp_path, n=12)
    # 5 cm and 4 deg per frame: 15 cm (or 12 deg) is reached every 3 frames.
    res = sparsify_database(path, tmp_path / "sparse", min_dist=0.15, min_yaw_deg=12.0)
    assert (res.n_in, res.n_out) == (12, 4)
    db = load_database(tmp_path / "sparse")
    assert db.ids.tolist() == [0, 3, 6, 9]
    assert np.array_equal(db.descriptors, src["desc"][[0, 3, 6, 9]])
    assert np.array_equal(db.poses, src["poses"][[0, 3, 6, 9]])
    assert db.images == ["000000.jpg", "000003.jpg", "000006.jpg", "000009.jpg"]
    assert db.image_path(1).read_bytes() == src["imgs"][3][0]
    assert db.meta["thresholds"] == {"min_dist": 0.15, "min_yaw_deg": 12.0}
    assert db.meta["sparsified_from"]["n"] == 12 and db.meta["backbone"] == "test"
    # Yaw only (distance rule off): 8 deg is reached every 2nd frame.
    assert sparsify_database(path, tmp_path / "yaw", 1e9, 8.0).n_out == 6
    with pytest.raises(DatabaseError, match="already exists"):
        sparsify_database(path, tmp_path / "sparse", 0.15, 12.0)
    assert sparsify_database(path, tmp_path / "sparse", 0.0, 0.0, force=True).n_out == 12
    with pytest.raises(DatabaseError, match="other than"):
        sparsify_database(path, path, 0.15, 10.0)


def test_image_bytes_as_they_came() -> None:
    rgb = np.random.default_rng(1).integers(0, 256, (8, 10, 3), dtype=np.uint8)
    jpg = _jpeg(rgb)
    assert image_bytes_and_ext("jpeg", jpg, None) == (jpg, "jpg")
    data, ext = image_bytes_and_ext("rgb8", None, rgb)
    assert ext == "png"
    back = cv2.cvtColor(cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)
    assert np.array_equal(back, rgb)  # lossless


def test_embedding_cache(tmp_path: Path) -> None:
    root = cache_dir_for(tmp_path / "db")
    assert root == tmp_path / ".db.cache"
    ident = {"backbone": "b", "weights_sha256": "w", "dim": 4, "preprocessing": {}}
    c = EmbeddingCache(root, ident)
    k1, k2 = EmbeddingCache.key(b"one"), EmbeddingCache.key(b"two")
    assert len(k1) == 64 and c.get(k1) is None
    c.put([k1, k2], np.arange(8, dtype=np.float32).reshape(2, 4))
    c.put([EmbeddingCache.key(b"three")], np.ones((1, 4), np.float32))
    again = EmbeddingCache(root, ident)
    assert len(again) == 3 and np.array_equal(again.get(k2), [4, 5, 6, 7])
    other = EmbeddingCache(root, {**ident, "weights_sha256": "x"})
    assert len(other) == 0  # another backbone identity never sees these vectors
    again.clear()
    assert not root.exists() and len(EmbeddingCache(root, ident)) == 0


def test_empty_and_mismatched_inputs(tmp_path: Path) -> None:
    with pytest.raises(DatabaseError, match="must match"):
        save_database(tmp_path / "x", np.zeros((2, 3)), [0], [(b"", "jpg")] * 2, np.zeros((2, 4)), {})
    with (
        pytest.raises(DatabaseError, match="2 descriptors for 1 frames"),
        DatabaseWriter(tmp_path / "y") as w,
    ):
        w.add(0, (0.0, 0.0, 0.0), b"x", "jpg")
        w.finish(np.zeros((2, 4)), {})
    with pytest.raises(DatabaseError, match="dtype 'int8'"), DatabaseWriter(tmp_path / "z") as w:
        w.finish(np.zeros((0, 4)), {}, dtype="int8")
    assert list(tmp_path.iterdir()) == []
