from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from vprtool.core.grid import OccupancyGrid
from vprtool.errors import MapError
from vprtool.io.maps import load_map, save_map


def _write(tmp: Path, pixels: np.ndarray, yaml_text: str, name: str = "m.pgm") -> Path:
    cv2.imwrite(str(tmp / name), pixels)
    y = tmp / "m.yaml"
    y.write_text(yaml_text)
    return y


# top image row first: 0 black (occupied), 254 white (free), 205 grey (unknown), 128 mid
PIX = np.array([[0, 254, 205], [128, 0, 254]], dtype=np.uint8)


def test_trinary_flip_and_thresholds(tmp_path: Path) -> None:
    y = _write(
        tmp_path,
        PIX,
        "image: m.pgm\nresolution: 0.1\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n",
    )
    g = load_map(y)
    # row 0 of the grid is the image's bottom row
    assert g.data.tolist() == [[-1, 100, 0], [100, 0, -1]]


def test_negate_and_scale_and_raw(tmp_path: Path) -> None:
    y = _write(
        tmp_path,
        PIX,
        "image: m.pgm\nresolution: 0.1\norigin: [0, 0, 0]\nnegate: 1\noccupied_thresh: 0.65\nfree_thresh: 0.196\n",
    )
    # negate: p = value/255 → 254 occupied, 0 free, 205 (0.80) occupied, 128 (0.50) unknown
    assert load_map(y).data.tolist() == [[-1, 0, 100], [0, 100, 100]]
    y = _write(
        tmp_path,
        PIX,
        "image: m.pgm\nmode: scale\nresolution: 0.1\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n",
    )
    p = (255 - 128) / 255.0
    assert load_map(y).data[0, 0] == round(99 * (p - 0.196) / (0.65 - 0.196))
    y = _write(
        tmp_path,
        PIX,
        "image: m.pgm\nmode: raw\nresolution: 0.1\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n",
    )
    assert load_map(y).data.tolist() == [[128, 0, 254], [0, 254, 205]]


def test_origin_yaw_is_honoured(tmp_path: Path) -> None:
    y = _write(
        tmp_path,
        PIX,
        "image: m.pgm\nresolution: 0.5\norigin: [2.0, 1.0, 1.5707963267948966]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n",
    )
    g = load_map(y)
    # cell (col 1, row 0) centre local (0.75, 0.25), rotated by +90 deg about the origin
    assert np.allclose(g.cell_to_world([1, 0]), [2.0 - 0.25, 1.0 + 0.75])
    assert g.value_at(np.array([[2.0 - 0.25, 1.0 + 0.75]]))[0] == 100


def test_png_and_relative_image_path(tmp_path: Path) -> None:
    (tmp_path / "img").mkdir()
    cv2.imwrite(str(tmp_path / "img" / "m.png"), PIX)
    (tmp_path / "m.yaml").write_text(
        "image: img/m.png\nresolution: 0.1\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n"
    )
    assert load_map(tmp_path / "m.yaml").data.tolist() == [[-1, 100, 0], [100, 0, -1]]


def test_save_load_round_trip(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    data = rng.choice(np.array([-1, 0, 100], dtype=np.int16), size=(31, 17))
    g = OccupancyGrid(data, 0.05, (-3.0, 4.5, 0.25))
    save_map(g, tmp_path / "out.yaml")
    g2 = load_map(tmp_path / "out.yaml")
    assert np.array_equal(g2.data, data)
    assert g2.resolution == 0.05 and g2.origin == pytest.approx((-3.0, 4.5, 0.25))


@pytest.mark.parametrize(
    "text, needle",
    [
        ("image: m.pgm\norigin: [0, 0, 0]\n", "resolution"),
        ("image: missing.pgm\nresolution: 0.1\norigin: [0, 0, 0]\n", "does not exist"),
        ("image: m.pgm\nresolution: 0.1\norigin: [a, 0, 0]\n", "origin"),
        ("image: m.pgm\nresolution: 0.1\norigin: [0, 0]\n", "origin"),
        ("image: m.pgm\nresolution: 0.1\norigin: [0, 0, 0]\nmode: weird\n", "mode"),
        ("resolution: 0.1\norigin: [0, 0, 0]\n", "image"),
        ("[unclosed", "YAML"),
    ],
)
def test_bad_yaml(tmp_path: Path, text: str, needle: str) -> None:
    y = _write(tmp_path, PIX, text)
    with pytest.raises(MapError, match=needle):
        load_map(y)


def test_willow_loads_with_sensible_fractions(willow_yaml: Path) -> None:
    g = load_map(willow_yaml)
    assert (g.width, g.height) == (1165, 945)
    f = g.fractions()
    assert 0.3 < f["free"] < 0.7
    assert 0.005 < f["occupied"] < 0.05
    assert 0.3 < f["unknown"] < 0.7
    # a building: walls close to most free cells
    d = g.distance_field(2.0)
    assert float(np.median(d[g.free_mask()])) < 1.5


def test_named_pipes_are_refused_not_read(tmp_path: Path) -> None:
    import os

    from vprtool.io.maps import load_map, read_map_yaml

    fifo = tmp_path / "map.yaml"
    os.mkfifo(fifo)
    with pytest.raises(MapError, match="named pipe"):
        read_map_yaml(fifo)
    (tmp_path / "m.yaml").write_text("image: img.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n")
    os.mkfifo(tmp_path / "img.pgm")
    with pytest.raises(MapError, match="map image .*img.pgm is a named pipe"):
        load_map(tmp_path / "m.yaml")


def test_truncated_pgm_is_one_error_without_opencv_noise(
    tmp_path: Path, capfd: pytest.CaptureFixture[str]
) -> None:
    from vprtool.io.maps import load_map

    (tmp_path / "img.pgm").write_bytes(b"P5\n100 100\n255\n" + b"\xfe" * 50)
    (tmp_path / "m.yaml").write_text("image: img.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n")
    with pytest.raises(MapError, match="cannot decode image"):
        load_map(tmp_path / "m.yaml")
    assert capfd.readouterr().err == ""
