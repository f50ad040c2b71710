"""Fig. 4: the paper's scenario (3 pursuers, 6 targets), snapshots at t = 6, 14, 22 and 30."""

from __future__ import annotations

import pursuit_nlp as pn
from pursuit_nlp.plots import plot_snapshots

from .common import SCENARIOS, save, timed_solve


def main() -> None:
    sc = pn.load_scenario(SCENARIOS / "paper_fig4.yaml")
    print("solving paper_fig4 (greedy IPOPT, as in the paper):")
    res = timed_solve(sc)
    fig = plot_snapshots(res, sc, times=(6, 14, 22, 30))
    fig.suptitle("Fig. 4: target means (black *) and pursuer paths (green, blue, red squares)")
    save(fig, "fig4_snapshots")


if __name__ == "__main__":
    main()
