"""The shipped search-and-rescue mission: a lost hiker's heat map, two no-fly zones, two kinds
of drones, back on their pads at the end; trajectory snapshots at t = 10, 20, 30, 40."""

from __future__ import annotations

import pursuit_nlp as pn
from pursuit_nlp.plots import plot_snapshots

from .common import SCENARIOS, save, timed_solve


def main() -> None:
    sc = pn.load_scenario(SCENARIOS / "search_and_rescue.yaml")
    print("solving search_and_rescue (greedy, the default solver):")
    res = timed_solve(sc)
    fig = plot_snapshots(res, sc, times=(10, 20, 30, 40))
    fig.suptitle(
        "search and rescue: quadcopters (squares) and survey drones (triangles) over the "
        "hiker's prior map, home at t = 40"
    )
    save(fig, "search_and_rescue")


if __name__ == "__main__":
    main()
