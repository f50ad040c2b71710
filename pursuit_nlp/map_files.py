"""Reading prior heat maps (``targets.maps``): raster files to checked :class:`PriorMap` values.

A map's raster is a piecewise-constant density: one value per pixel, proportional to the
probability of the pixel (the values are normalised to sum to 1; their scale means
nothing).  Three formats, by the file's suffix:

* ``.png``: a greyscale image (8- or 16-bit, or 32-bit integer or float); black is no
  mass.  Row 0 is the upper edge of the map's region (largest ``y``), column 0 its left
  edge (smallest ``x``), as the image is seen.  2-D only.
* ``.csv``: rows of comma-separated numbers, oriented as the image (row 0 = upper edge).
  2-D only.
* ``.npy``: a NumPy array of the region's dimension (1, 2 or 3) in the package's axis
  order: ``a[i, j]`` is the pixel ``i``-th along x and ``j``-th along y, index 0 at the
  region's lower bound, as :func:`numpy.meshgrid` with ``indexing="ij"`` makes it.

Every way a raster can be unusable (missing, unreadable, of the wrong shape, with negative,
NaN or infinite values, with no mass at all) is one
:class:`~pursuit_nlp.exceptions.ScenarioError` naming the field (``targets.maps[0].file``)
and the file.
"""

from __future__ import annotations

import csv
import io
import stat
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .exceptions import ScenarioError
from .fields import join, kind, mapping, number, psd, show, vector
from .limits import MAX_TARGETS
from .scenario import PriorMap, Region
from .values import frozen_array

__all__ = ["MAP_SUFFIXES", "MAX_MAP_BYTES", "maps_section", "read_raster"]

#: The raster formats, by suffix.
MAP_SUFFIXES = (".npy", ".csv", ".png")
#: Largest raster file read (bytes).
MAX_MAP_BYTES = 64 * 1024**2
#: Greyscale modes of PIL read as they are (8-bit, 16-bit, 32-bit integer, 32-bit float).
_GREY_MODES = ("L", "I;16", "I;16B", "I;16L", "I", "F")


def maps_section(data: Any, region: Region, base: Path) -> tuple[PriorMap, ...]:
    """The ``targets.maps`` list: each map's raster read (relative to ``base``) and checked."""
    path = "targets.maps"
    if not isinstance(data, list) or not data:
        got = "an empty list" if isinstance(data, list) else kind(data)
        raise ScenarioError(path, f"must be a non-empty list of maps, not {got}")
    return tuple(_prior_map(item, join(path, i), region, base) for i, item in enumerate(data))


def _prior_map(data: Any, path: str, region: Region, base: Path) -> PriorMap:
    data = mapping(data, path, ("file", "region", "expected"), ("diffusion_cov",))
    m = region.dim
    box = _map_region(data["region"], join(path, "region"), region)
    expected = number(data["expected"], join(path, "expected"))
    if not 0 < expected <= MAX_TARGETS:
        raise ScenarioError(
            join(path, "expected"),
            f"must be greater than 0 and at most {MAX_TARGETS:,} (targets), not {expected:g}",
        )
    if "diffusion_cov" in data:
        D = psd(data["diffusion_cov"], join(path, "diffusion_cov"), m, "the region's dimension")
    else:
        D = frozen_array(np.zeros((m, m)))
    name = data["file"]
    if not isinstance(name, str) or not name.strip():
        raise ScenarioError(join(path, "file"), f"must be a file name, not {show(name)}")
    values = read_raster(base / name, join(path, "file"), m, name)
    return PriorMap(name, _normalised(values), box, expected, D)


def _map_region(data: Any, path: str, region: Region) -> Region:
    """The map's box: of the region's dimension, not empty, inside the scenario's region."""
    data = mapping(data, path, ("lower", "upper"), ())
    m = region.dim
    lower = vector(data["lower"], join(path, "lower"), m, "the region's dimension")
    upper = vector(data["upper"], join(path, "upper"), m, "the region's dimension")
    for a in range(m):
        if not upper[a] > lower[a]:
            raise ScenarioError(
                f"{path}.upper[{a}]",
                f"must exceed {path}.lower[{a}] ({upper[a]:g} <= {lower[a]:g})",
            )
    # a map is a prior over Q: mass it would put outside would be lost before the first step
    slack = 1e-9 * (region.upper - region.lower)
    out = np.flatnonzero((lower < region.lower - slack) | (upper > region.upper + slack))
    if out.size:
        a = int(out[0])
        raise ScenarioError(
            path,
            f"does not fit in the scenario's region: along axis {a} it covers "
            f"[{lower[a]:g}, {upper[a]:g}], the region [{region.lower[a]:g}, {region.upper[a]:g}]",
        )
    # within the slack, on Q's faces: a map's mass lies in Q exactly
    return Region(
        frozen_array(np.maximum(lower, region.lower)), frozen_array(np.minimum(upper, region.upper))
    )


def read_raster(file: Path, path: str, dim: int, name: str | None = None) -> np.ndarray:
    """The raster of ``file`` as an array in the package's axis order (index 0 at the
    lower bound of each axis), checked: finite, nonnegative, with some mass, of ``dim``
    axes.  ``path`` is the field named in errors, ``name`` the file as the scenario gives it.

    Raises
    ------
    ScenarioError
        ``path: 'name': what is wrong``.
    """
    shown = show(name if name is not None else str(file))

    def fail(message: str) -> ScenarioError:
        return ScenarioError(path, f"{shown}: {message}")

    suffix = file.suffix.lower()
    if suffix not in MAP_SUFFIXES:
        raise fail(f"must be a {', '.join(MAP_SUFFIXES[:-1])} or {MAP_SUFFIXES[-1]} file")
    if suffix != ".npy" and dim != 2:
        raise fail(f"a {suffix} map is 2-D, the region is {dim}-D (use an .npy array)")
    raw = _read_bytes(file, fail)
    reader = {".npy": _npy, ".csv": _csv, ".png": _png}[suffix]
    values = reader(raw, fail)
    if values.ndim != dim or values.size == 0:
        raise fail(f"holds an array of shape {values.shape}; the map needs {dim} axes, none empty")
    if suffix != ".npy":
        values = values[::-1].T  # image rows (top first) and columns -> x and y axes
    bad = ~np.isfinite(values)
    if bad.any():
        raise fail(f"has NaN or infinite values (first at {_where(bad, suffix)})")
    if values.min() < 0:
        low = values < 0
        raise fail(f"has negative values ({values.min():g}, first at {_where(low, suffix)})")
    if not values.max() > 0:
        raise fail("holds no mass (every value is zero)")
    return values


def _normalised(values: np.ndarray) -> np.ndarray:
    """Pixel probabilities: ``values`` scaled to sum to 1 (by their maximum first, so that
    no sum overflows)."""
    v = values / values.max()
    return frozen_array(v / v.sum())


def _where(mask: np.ndarray, suffix: str) -> str:
    """The first flagged pixel, named as the file indexes it (row and column for images)."""
    if suffix == ".npy":
        index = np.unravel_index(int(np.argmax(mask)), mask.shape)
        return f"index {list(map(int, index))}"
    rows_first = mask.T[::-1]  # back to the file's orientation
    r, c = np.unravel_index(int(np.argmax(rows_first)), rows_first.shape)
    return f"row {int(r)}, column {int(c)}"


def _read_bytes(file: Path, fail: Any) -> bytes:
    try:
        info = file.stat()
    except FileNotFoundError:
        raise fail(f"no such file (looked for {file})") from None
    except OSError as exc:
        raise fail(f"cannot be read ({exc.strerror})") from None
    if not stat.S_ISREG(info.st_mode):
        raise fail("is not a regular file")
    if info.st_size > MAX_MAP_BYTES:
        raise fail(f"is {info.st_size:,} bytes; a map file may have at most {MAX_MAP_BYTES:,}")
    try:
        return file.read_bytes()
    except OSError as exc:
        raise fail(f"cannot be read ({exc.strerror})") from None


def _npy(raw: bytes, fail: Any) -> np.ndarray:
    try:
        a = np.load(io.BytesIO(raw), allow_pickle=False)
    except (ValueError, OSError, EOFError):
        raise fail("is not a readable .npy array") from None
    if isinstance(a, Mapping) or not isinstance(a, np.ndarray):
        raise fail("is not a single .npy array")
    if not (np.issubdtype(a.dtype, np.number) or a.dtype == bool) or np.iscomplexobj(a):
        raise fail(f"holds values of type {a.dtype}, not real numbers")
    return np.asarray(a, dtype=float)


def _csv(raw: bytes, fail: Any) -> np.ndarray:
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise fail("is not a UTF-8 text file") from None
    rows = [r for r in csv.reader(io.StringIO(text)) if any(x.strip() for x in r)]
    values = []
    for i, row in enumerate(rows):
        try:
            values.append([float(x) for x in row])
        except ValueError:
            word = next(x for x in row if not _is_float(x))
            raise fail(f"row {i}: {show(word.strip())} is not a number") from None
        if len(values[i]) != len(values[0]):
            raise fail(f"row {i} has {len(values[i])} values, row 0 has {len(values[0])}")
    return np.array(values, dtype=float).reshape(len(values), -1)


def _is_float(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _png(raw: bytes, fail: Any) -> np.ndarray:
    from PIL import Image, UnidentifiedImageError  # (only a .png map needs it)

    try:
        with Image.open(io.BytesIO(raw)) as image:
            fmt, mode = image.format, image.mode
            a = np.asarray(image, dtype=float)
    except (UnidentifiedImageError, OSError, ValueError, SyntaxError):
        raise fail("is not a readable PNG image") from None
    if fmt != "PNG":
        raise fail(f"is not a PNG image (it is {fmt})")
    if mode == "RGB" and np.all(a == a[..., :1]):
        return a[..., 0]  # grey saved as colour: the three channels agree
    if mode not in _GREY_MODES:
        raise fail(f"is an image of mode {mode} (colour or transparency); a map must be greyscale")
    return a
