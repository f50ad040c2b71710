"""Reading prior heat maps: the three formats, their orientation, and every bad file's error."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from factories import ROOT, one_dimensional, small_dict
from PIL import Image
from references import fails

import pursuit_nlp as pn

#: An asymmetric raster as an image shows it: row 0 is the upper edge, column 0 the left.
IMAGE = np.array(
    [
        [9, 0, 0, 0, 1],
        [0, 0, 2, 0, 0],
        [0, 3, 0, 0, 0],
    ],
    dtype=float,
)


@pytest.fixture(autouse=True)
def _in_tmp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Every test runs in its own folder: a scenario given as a mapping reads its maps
    relative to the working directory, and the messages quote the short names."""
    monkeypatch.chdir(tmp_path)


def with_map(folder: Path, name: str, **changes: Any) -> dict[str, Any]:
    """``small_dict`` ([-2, 2]^2) with one map of ``file`` (in ``folder``, the working
    directory) over [-2, 2] x [-1, 2] and no Gaussian target."""
    del folder
    entry = {"file": name, "region": {"lower": [-2, -1], "upper": [2, 2]}}
    entry |= {"expected": 1.0, **changes}
    d = small_dict()
    d["targets"] = {"maps": [entry]}
    return d


def write_png(path: Path, image: np.ndarray, bits: int = 8) -> Path:
    Image.fromarray(image.astype(np.uint8 if bits == 8 else np.uint16)).save(path)
    return path


def write_csv(path: Path, image: np.ndarray) -> Path:
    path.write_text("\n".join(",".join(f"{v:g}" for v in row) for row in image) + "\n")
    return path


def test_png_csv_and_npy_give_the_same_map(tmp_path: Path) -> None:
    write_png(tmp_path / "m.png", IMAGE)
    write_csv(tmp_path / "m.csv", IMAGE)
    np.save(tmp_path / "m.npy", IMAGE[::-1].T)  # the package's axis order: [i_x, i_y]
    maps = [pn.load_scenario(with_map(tmp_path, f"m.{s}")).maps[0] for s in ("png", "csv", "npy")]
    assert maps[0].masses.shape == (5, 3)
    for other in maps[1:]:
        np.testing.assert_allclose(other.masses, maps[0].masses, rtol=0, atol=1e-15)
    np.testing.assert_allclose(maps[0].masses.sum(), 1.0, rtol=0, atol=1e-15)


def test_row_0_of_an_image_is_the_upper_edge(tmp_path: Path) -> None:
    """The bright pixel at row 0, column 0 of the image is the map's upper-left corner:
    smallest x, largest y."""
    write_png(tmp_path / "m.png", IMAGE)
    m = pn.load_scenario(with_map(tmp_path, "m.png")).maps[0]
    assert np.argmax(m.masses) == np.ravel_multi_index((0, 2), m.masses.shape)
    assert m.masses[0, 2] == pytest.approx(9.0 / IMAGE.sum())
    assert m.masses[1, 0] == pytest.approx(3.0 / IMAGE.sum())  # bottom row, second column


def test_npy_index_0_is_the_lower_bound(tmp_path: Path) -> None:
    a = np.zeros((4, 3))
    a[3, 0] = 1.0  # largest x, smallest y
    np.save(tmp_path / "m.npy", a)
    m = pn.load_scenario(with_map(tmp_path, "m.npy")).maps[0]
    assert m.masses[3, 0] == 1.0
    np.testing.assert_allclose(m.pixel_width, [1.0, 1.0])


def test_a_sixteen_bit_png_and_grey_saved_as_rgb(tmp_path: Path) -> None:
    write_png(tmp_path / "m.png", IMAGE * 1000, bits=16)
    Image.fromarray(np.repeat(IMAGE[..., None], 3, axis=2).astype(np.uint8)).save(
        tmp_path / "c.png"
    )
    grey = pn.load_scenario(with_map(tmp_path, "m.png")).maps[0]
    rgb = pn.load_scenario(with_map(tmp_path, "c.png")).maps[0]
    np.testing.assert_allclose(grey.masses, rgb.masses, rtol=0, atol=1e-15)


def test_a_relative_file_is_found_beside_the_scenario(tmp_path: Path) -> None:
    (tmp_path / "sub").mkdir()
    np.save(tmp_path / "sub" / "m.npy", np.ones((4, 3)))
    path = tmp_path / "sub" / "case.yaml"
    path.write_text(yaml.safe_dump(with_map(tmp_path, "m.npy")))
    sc = pn.load_scenario(path)
    assert sc.maps[0].file == "m.npy" and sc.n_targets == 0
    np.testing.assert_allclose(sc.maps[0].masses, 1.0 / 12.0)


def test_maps_mix_with_gaussian_targets(tmp_path: Path) -> None:
    np.save(tmp_path / "m.npy", np.ones((4, 3)))
    d = with_map(tmp_path, "m.npy")
    d["targets"]["list"] = small_dict()["targets"]["list"]
    d["targets"]["dynamics"] = small_dict()["targets"]["dynamics"]
    sc = pn.load_scenario(d)
    assert sc.n_targets == 2 and len(sc.maps) == 1


# ---------------------------------------------------------------------------
# Errors: one line, naming the field and the file


def _bad_files(folder: Path) -> dict[str, str]:
    """Bad raster files by name, made in ``folder``; the message each must give."""
    np.save(folder / "line.npy", np.ones(5))
    np.save(folder / "negative.npy", np.array([[1.0, -0.5], [0.0, 1.0]]))
    np.save(folder / "nan.npy", np.array([[1.0, np.nan], [0.0, 1.0]]))
    np.save(folder / "zero.npy", np.zeros((3, 2)))
    np.save(folder / "text.npy", np.array([["a", "b"]]))
    np.save(folder / "empty.npy", np.zeros((0, 3)))
    (folder / "garbage.npy").write_bytes(b"not an array at all")
    (folder / "garbage.png").write_bytes(b"\x89PNG not really")
    red = np.zeros((2, 2, 3), dtype=np.uint8)
    red[..., 0] = 255
    Image.fromarray(red).save(folder / "red.png")
    (folder / "ragged.csv").write_text("1,2,3\n4,5\n")
    (folder / "word.csv").write_text("1,2\n3,lots\n")
    (folder / "m.tif").write_bytes(b"")
    (folder / "folder.npy").mkdir()
    return {
        "missing.npy": "'missing.npy': no such file (looked for missing.npy)",
        "line.npy": "'line.npy': holds an array of shape (5,); the map needs 2 axes, none empty",
        "empty.npy": "'empty.npy': holds an array of shape (0, 3); the map needs 2 axes, none empty",
        "negative.npy": "'negative.npy': has negative values (-0.5, first at index [0, 1])",
        "nan.npy": "'nan.npy': has NaN or infinite values (first at index [0, 1])",
        "zero.npy": "'zero.npy': holds no mass (every value is zero)",
        "text.npy": "'text.npy': holds values of type <U1, not real numbers",
        "garbage.npy": "'garbage.npy': is not a readable .npy array",
        "garbage.png": "'garbage.png': is not a readable PNG image",
        "red.png": "'red.png': is an image of mode RGB (colour or transparency); a map must be greyscale",
        "ragged.csv": "'ragged.csv': row 1 has 2 values, row 0 has 3",
        "word.csv": "'word.csv': row 1: 'lots' is not a number",
        "m.tif": "'m.tif': must be a .npy, .csv or .png file",
        "folder.npy": "'folder.npy': is not a regular file",
    }


def test_every_bad_file_is_one_scenario_error_naming_the_field_and_the_file(
    tmp_path: Path,
) -> None:
    for name, message in _bad_files(tmp_path).items():
        error = fails(with_map(tmp_path, name), f"targets.maps[0].file: {message}")
        assert error.path == "targets.maps[0].file"


def test_a_bad_image_pixel_is_named_by_row_and_column(tmp_path: Path) -> None:
    image = IMAGE.copy()
    image[2, 1] = -1.0
    write_csv(tmp_path / "m.csv", image)
    fails(
        with_map(tmp_path, "m.csv"),
        "targets.maps[0].file: 'm.csv': has negative values (-1, first at row 2, column 1)",
    )


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        (
            "region",
            {"lower": [-3, -1], "upper": [2, 2]},
            "targets.maps[0].region: does not fit in the scenario's region: along axis 0 it "
            "covers [-3, 2], the region [-2, 2]",
        ),
        (
            "region",
            {"lower": [-1, 1], "upper": [1, 1]},
            "targets.maps[0].region.upper[1]: must exceed targets.maps[0].region.lower[1] (1 <= 1)",
        ),
        (
            "region",
            {"lower": [-1], "upper": [1, 1]},
            "targets.maps[0].region.lower: must have length 2 (the region's dimension), not 1",
        ),
        (
            "expected",
            0,
            "targets.maps[0].expected: must be greater than 0 and at most 100,000 (targets), not 0",
        ),
        (
            "expected",
            "1",
            "targets.maps[0].expected: must be a number, not the string '1' (remove the quotes)",
        ),
        (
            "diffusion_cov",
            [[0.01, 0.02], [0.02, 0.01]],
            "targets.maps[0].diffusion_cov: not positive semidefinite (eigenvalues -0.01, 0.03)",
        ),
        ("file", 3, "targets.maps[0].file: must be a file name, not 3"),
        (
            "colour",
            "red",
            "targets.maps[0].colour: unknown key (valid keys: diffusion_cov, expected, file, region)",
        ),
    ],
)
def test_bad_map_fields(tmp_path: Path, field: str, value: Any, message: str) -> None:
    np.save(tmp_path / "m.npy", np.ones((4, 3)))
    fails(with_map(tmp_path, "m.npy", **{field: value}), message)


def test_an_empty_maps_list_and_no_targets_at_all() -> None:
    d = small_dict()
    d["targets"]["maps"] = []
    fails(d, "targets.maps: must be a non-empty list of maps, not an empty list")
    d = small_dict()
    d["targets"] = {"dynamics": d["targets"]["dynamics"]}
    fails(d, "targets.list: is required")


def test_the_command_line_prints_a_bad_map_in_one_line_and_exits_2(tmp_path: Path) -> None:
    np.save(tmp_path / "m.npy", -np.ones((4, 3)))
    (tmp_path / "case.yaml").write_text(yaml.safe_dump(with_map(tmp_path, "m.npy")))
    for command in ("validate", "solve"):
        proc = subprocess.run(
            [sys.executable, "-m", "pursuit_nlp", command, "case.yaml"],
            cwd=tmp_path,
            env={**os.environ, "PYTHONPATH": str(ROOT)},  # this tree's package, from any folder
            capture_output=True,
            text=True,
            check=False,
            timeout=120,
        )
        assert proc.returncode == 2, proc.stderr
        assert proc.stderr.splitlines() == [
            "error: case.yaml: targets.maps[0].file: 'm.npy': has negative values "
            "(-1, first at index [0, 0])"
        ]


def test_a_map_a_rounding_beyond_the_region_lies_on_its_face(tmp_path: Path) -> None:
    np.save(tmp_path / "m.npy", np.ones((4, 3)))
    d = with_map(tmp_path, "m.npy", region={"lower": [-2 - 1e-12, -1], "upper": [2, 2 + 1e-12]})
    sc = pn.load_scenario(d)
    np.testing.assert_array_equal(sc.maps[0].region.lower, [-2, -1])
    np.testing.assert_array_equal(sc.maps[0].region.upper, [2, 2])
    assert abs(pn.coverage_weights(sc)[0].sum() - 1.0) <= 1e-12


def test_a_one_dimensional_map(tmp_path: Path) -> None:
    np.save(tmp_path / "m.npy", np.array([0.0, 1.0, 3.0, 0.0]))
    d = one_dimensional()
    d["targets"]["maps"] = [
        {"file": "m.npy", "region": {"lower": [-1.0], "upper": [1.0]}, "expected": 1.0}
    ]
    sc = pn.load_scenario(d)
    W = pn.coverage_weights(sc)
    assert W.min() >= 0 and abs(W[0].sum() - (1.0 + sc.n_targets)) <= 1e-9
    np.testing.assert_allclose(sc.maps[0].masses, [0.0, 0.25, 0.75, 0.0])
    write_csv(tmp_path / "m.csv", np.ones((2, 2)))
    d["targets"]["maps"][0]["file"] = "m.csv"
    fails(
        d, "targets.maps[0].file: 'm.csv': a .csv map is 2-D, the region is 1-D (use an .npy array)"
    )
