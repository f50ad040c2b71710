"""Fig. 2: the sensing function (eq. 6) for lambda = 0.25, 1 and 2 with f0 = 1."""

from __future__ import annotations

from pursuit_nlp.sweep_plots import plot_sensing

from .common import LAMBDAS, save


def main() -> None:
    ax = plot_sensing(LAMBDAS, f0=1.0, d_max=4.0)
    ax.set_title(r"Fig. 2: sensing function $f(d) = e^{-\lambda d^2}$")
    save(ax.figure, "fig2_sensing")


if __name__ == "__main__":
    main()
