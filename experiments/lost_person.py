"""``python -m experiments.lost_person``: the lost-person prior heat map shipped with the package.

Writes ``pursuit_nlp/scenarios/lost_person.npy``: a 120 x 60 raster over the 6 x 3
rectangle ``[0, 6] x [0, 3]`` (pixels of 0.05), in the package's ``.npy`` axis order
(``a[i, j]`` is the pixel ``i``-th along x, ``j``-th along y, index 0 at the lower
bound).  The prior follows the usual shape of lost-person statistics: the distance from
the last known point (a trailhead at ``(1.0, 2.3)``) has a mode 0.6 away and a
long tail; people drift to linear features, so a trail to the south-east and a stream
along the valley floor carry extra mass; a lake holds none.  The numbers are a plausible
illustration, not fitted to data.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

OUT = Path(__file__).resolve().parents[1] / "pursuit_nlp" / "scenarios" / "lost_person.npy"
LOWER, UPPER, PIXELS = np.array([0.0, 0.0]), np.array([6.0, 3.0]), (120, 60)


def _distance_to_segment(x: np.ndarray, y: np.ndarray, a: tuple, b: tuple) -> np.ndarray:
    (ax, ay), (bx, by) = a, b
    dx, dy = bx - ax, by - ay
    s = np.clip(((x - ax) * dx + (y - ay) * dy) / (dx * dx + dy * dy), 0.0, 1.0)
    return np.hypot(x - ax - s * dx, y - ay - s * dy)


def lost_person() -> np.ndarray:
    """The raster (unnormalised: a map's values are proportional to its pixels' mass)."""
    width = (UPPER - LOWER) / np.array(PIXELS)
    xs, ys = (LOWER[a] + (np.arange(PIXELS[a]) + 0.5) * width[a] for a in range(2))
    x, y = np.meshgrid(xs, ys, indexing="ij")
    r = np.hypot(x - 1.0, y - 2.3)
    distance = r * np.exp(-r / 0.6)  # a ring about the last known point, mode at 0.6 away
    trail = np.exp(-0.5 * (_distance_to_segment(x, y, (1.0, 2.3), (5.2, 0.8)) / 0.15) ** 2)
    stream = np.exp(-0.5 * ((y - (0.5 + 0.08 * x)) / 0.12) ** 2) / (1.0 + np.exp((1.5 - x) / 0.15))
    density = distance * (1.0 + 1.5 * trail + 1.0 * stream) + 0.01  # nowhere impossible...
    density[np.hypot(x - 3.6, y - 2.2) < 0.45] = 0.0  # ...but in the lake
    return density


def main() -> None:
    np.save(OUT, lost_person())
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
