"""Fig. 7: final configurations at t = 30 of the 3-pursuer, 6-target scenario for
lambda = 0.25, 1 and 2 (squares, circles and diamonds), overlaid."""

from __future__ import annotations

from pursuit_nlp.sweep_plots import plot_final_configurations

from .common import LAMBDAS, lambda_sweep, save


def main() -> None:
    scenarios, results = lambda_sweep()
    labels = [rf"$\lambda = {lam:g}$" for lam in LAMBDAS]
    ax = plot_final_configurations(results, scenarios, labels)
    ax.set_title("Fig. 7: final configuration (t = 30)\nfor three sensing decay rates")
    save(ax.figure, "fig7_lambda_sweep")


if __name__ == "__main__":
    main()
