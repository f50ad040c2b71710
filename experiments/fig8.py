"""Fig. 8: control effort (2-norm of each pursuer's P2 inputs) for lambda = 0.25, 1 and 2."""

from __future__ import annotations

from pursuit_nlp.sweep_plots import plot_effort_comparison

from .common import LAMBDAS, lambda_sweep, save


def main() -> None:
    _, results = lambda_sweep()
    fig = plot_effort_comparison(results, [rf"$\lambda = {lam:g}$" for lam in LAMBDAS])
    fig.suptitle(r"Fig. 8: control effort per pursuer ($P_t = I$), 3 pursuers, 6 targets")
    save(fig, "fig8_control_effort")


if __name__ == "__main__":
    main()
