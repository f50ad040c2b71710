"""The fixed cost of a solver iteration, on a problem whose functions cost nothing.

``python -m benchmarks.solver_floor`` solves a 6-variable problem with 3 collision-like
constraints (the size of fig4's greedy step) many times through CasADi's buffer
interface, with IPOPT and with sqpmethod/qrqp, and prints the time per solve and per
iteration: what the planner cannot go below, however cheap its objective.  It also
checks whether CasADi releases the GIL during a solve (a pure-Python thread run beside
the solves: if the two overlap, the wall time is shorter than the sum).
"""

from __future__ import annotations

import argparse
import threading
import time
from typing import Any

import casadi as ca
import numpy as np

from pursuit_nlp.buffered import BufferedSolver
from pursuit_nlp.solver_options import solver_defaults

__all__ = ["gil_overlap", "iteration_floor"]


def toy_problem(solver: str) -> BufferedSolver:
    x, p = ca.MX.sym("x", 6), ca.MX.sym("p", 6)
    f = ca.sumsqr(x - p) + ca.sum1(ca.exp(0.1 * x))
    g = ca.vertcat(
        *[
            ca.sumsqr(x[2 * i : 2 * i + 2] - x[2 * j : 2 * j + 2])
            for i, j in ((0, 1), (1, 2), (0, 2))
        ]
    )
    opts = solver_defaults(solver, 200)
    if solver == "sqpmethod":
        opts.pop("max_iter_eig")
    buffered = BufferedSolver(
        ca.nlpsol(f"floor_{solver}", solver, {"x": x, "p": p, "f": f, "g": g}, opts)
    )
    io = buffered.io
    io["p"][:] = [0.1, 0.2, 0.3, 0.4, 0.5, 0.6]
    io["lbx"][:], io["ubx"][:] = -1.0, 1.0
    io["lbg"][:], io["ubg"][:] = 0.04, np.inf
    return buffered


def iteration_floor(solver: str, solves: int = 300) -> dict[str, Any]:
    """Median time per solve and per iteration of the toy problem (5 batches of ``solves``)."""
    toy = toy_problem(solver)
    toy.evaluate()
    per_solve = []
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(solves):
            toy.evaluate()
        per_solve.append((time.perf_counter() - t0) / solves)
    stats = toy.stats()
    its = int(stats["iter_count"])
    ms = 1e3 * float(np.median(per_solve))
    return {
        "solver": solver,
        "ms_per_solve": ms,
        "iterations": its,
        "ms_per_iteration": ms / max(its, 1),
        "status": stats.get("return_status"),
    }


def gil_overlap(solves: int = 200, loop: int = 3_000_000) -> dict[str, float]:
    """Wall time of ``solves`` IPOPT toy solves and of a Python loop, apart and side by side."""
    toy = toy_problem("ipopt")

    def solve_all() -> None:
        for _ in range(solves):
            toy.evaluate()

    def python_loop() -> None:
        total = 0
        for i in range(loop):
            total += i

    t0 = time.perf_counter()
    solve_all()
    a = time.perf_counter() - t0
    t0 = time.perf_counter()
    python_loop()
    b = time.perf_counter() - t0
    t0 = time.perf_counter()
    thread = threading.Thread(target=python_loop)
    thread.start()
    solve_all()
    thread.join()
    together = time.perf_counter() - t0
    return {"solves_s": a, "python_s": b, "sum_s": a + b, "together_s": together}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--solves", type=int, default=300, help="solves per batch (5 batches)")
    args = parser.parse_args()
    for solver in ("ipopt", "sqpmethod"):
        r = iteration_floor(solver, args.solves)
        print(
            f"{r['solver']:10s} {r['ms_per_solve']:.3f} ms per solve, {r['iterations']} iterations, "
            f"{r['ms_per_iteration']:.3f} ms per iteration ({r['status']})"
        )
    g = gil_overlap()
    print(
        f"GIL: solves {g['solves_s']:.3f} s + Python loop {g['python_s']:.3f} s = {g['sum_s']:.3f} s; "
        f"side by side in two threads {g['together_s']:.3f} s"
    )


if __name__ == "__main__":
    main()
