"""Fig. 3: the aggregate density of four Gaussian targets, summed (eq. 12), over Q.

The paper does not give the four means and covariances; ``scenarios/fig3_four_targets.yaml``
chooses them.  Left: the density as a surface; right: as an image with contours, the
targets' means and 1-sigma ellipses.
"""

from __future__ import annotations

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Ellipse

import pursuit_nlp as pn
from pursuit_nlp.plots import plot_aggregate_density
from pursuit_nlp.plotting import density_image
from pursuit_nlp.quadrature import integration_grid
from pursuit_nlp.weights import step_weights

from .common import SCENARIOS, save


def main() -> None:
    sc = pn.load_scenario(SCENARIOS / "fig3_four_targets.yaml")
    t = sc.steps
    quad = integration_grid(sc.region, sc.grid)
    W = step_weights(sc, quad, t)
    density = density_image(quad, W)
    means, covs = pn.target_moments(sc, t)
    fig = Figure(figsize=(10.0, 4.6), layout="constrained")
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(1, 2, width_ratios=(1.0, 1.1))
    ax3 = fig.add_subplot(grid[0, 0], projection="3d")
    X, Y = np.meshgrid(*quad.axes)
    ax3.plot_surface(
        X, Y, density, cmap="viridis", rstride=1, cstride=1, linewidth=0, antialiased=True
    )
    ax3.set_xlabel("x")
    ax3.set_ylabel("y")
    ax3.set_zlabel(r"$\bar\Phi_t(q)$", labelpad=8)
    ax3.set_title(rf"aggregate density $\bar\Phi_t = \sum_i \phi_t^i$ (t = {t})")
    ax3.view_init(elev=35, azim=-60)
    ax = fig.add_subplot(grid[0, 1])
    plot_aggregate_density(sc, t, W, ax=ax, means=means)
    for k, (mu, cov) in enumerate(zip(means, covs, strict=True)):
        s, V = np.linalg.eigh(cov)
        ax.add_patch(
            Ellipse(
                tuple(mu),
                2 * np.sqrt(s[1]),
                2 * np.sqrt(s[0]),
                angle=float(np.degrees(np.arctan2(V[1, 1], V[0, 1]))),
                fill=False,
                edgecolor="w",
                linestyle="--",
                linewidth=1.0,
                label="1-sigma ellipses" if k == 0 else "_nolegend_",
            )
        )
    handles, labels = ax.get_legend_handles_labels()
    handles = [
        Line2D([], [], color="0.3", linestyle="--") if lab == "1-sigma ellipses" else h
        for h, lab in zip(handles, labels, strict=True)
    ]  # white on white would not show
    ax.legend(
        handles,
        labels,
        loc="upper center",
        bbox_to_anchor=(0.5, -0.13),
        ncol=3,
        fontsize="small",
        frameon=False,
    )
    ax.set_title(f"four Gaussian targets, t = {t}")
    fig.suptitle("Fig. 3: aggregate density over-approximation (Boole's bound, eq. 12)")
    save(fig, "fig3_density")


if __name__ == "__main__":
    main()
