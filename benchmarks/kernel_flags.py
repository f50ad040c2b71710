"""What the coverage kernel's compiler flags buy: one evaluation, flag set by flag set.

``python -m benchmarks.kernel_flags`` builds the patch kernel three times, each in its own
temporary cache: ``-O3 -fno-math-errno`` alone, with the sums free to be reordered
(:data:`~pursuit_nlp.patch_coverage.FLAGS`), and with the processor's instructions too
(what the planner uses).  On three fleets it times a whole evaluation (value, gradient,
diagonal and cross Hessian blocks, at a new point each time: nothing kept from the call
before) and prints the median of ``--repeats`` calls per flag set, alternating the sets,
with the largest relative difference of the values from the first set's:

* fig4's dense objective: 3 pursuers, every patch the whole 40 x 40 grid, every pair;
* the ``swarm`` study's 30 pursuers on 200^2 and 100 pursuers on 500^2 cells, on patches.

Then the same for CasADi's generated C of fig4's objective (value, gradient, Hessian: what
is compiled where the kernel is not, :data:`~pursuit_nlp.compiled.FLAGS`): each flag set's
compile time (median of three), the time of its value, gradient and Hessian (median of
``--repeats``, alternating) and how far their outputs are from the first set's.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any

import casadi as ca
import numpy as np

import pursuit_nlp as pn
from pursuit_nlp import compiled
from pursuit_nlp.objective import CoverageObjective, coverage_derivatives
from pursuit_nlp.patch_coverage import FLAGS, SOURCE, PatchKernel, load_kernel
from pursuit_nlp.patches import patch_ranges, truncation_radius

from .harness import SCENARIOS
from .swarm import swarm_dict

__all__ = ["FLAG_SETS", "GENERATED_FLAG_SETS", "fleets", "time_flags", "time_generated"]

#: (name, flags, for the processor)
FLAG_SETS = (
    ("-O3", ("-O3", "-fno-math-errno"), False),
    ("+ reordered sums", FLAGS, False),
    ("+ -march=native", FLAGS, True),
)

#: flag sets of the generated code: the package's first
GENERATED_FLAG_SETS = (compiled.FLAGS, ("-O1",), ("-O2",), ("-O3",))


def fleets() -> list[tuple[str, dict[str, Any]]]:
    """The kernel's inputs of each fleet: weights, positions, sensors, patches and pairs."""
    out = []
    fig4 = pn.load_scenario(SCENARIOS / "paper_fig4.yaml")
    cases = [("fig4 dense, 3 p on 40^2", fig4, True)]
    for n, cells in ((30, 200), (100, 500)):
        cases.append(
            (
                f"swarm {n} p on {cells}^2",
                pn.load_scenario(swarm_dict(n, cells, 2, "sqpmethod")),
                False,
            )
        )
    for name, sc, dense in cases:
        obj = CoverageObjective(sc)
        P = sc.initial_positions
        n = P.shape[0]
        # dense: every patch the whole grid and every pair (what the dense objective runs)
        radius = np.full(n, np.inf) if dense else truncation_radius(sc.lambdas, sc.f0s)
        first, last = patch_ranges(obj.quad.axes, P, P, radius)
        reach = 2.0 * float(np.max(radius)) + 1.0
        d = np.linalg.norm(P[:, None] - P[None], axis=-1)
        pairs = np.array([(i, j) for i in range(n) for j in range(i + 1, n) if d[i, j] < reach])
        kernel_in = {"W": obj.weights()[1], "P": P, "lams": sc.lambdas, "f0s": sc.f0s}
        out.append(
            (
                name,
                {"axes": obj.quad.axes, **kernel_in, "first": first, "last": last, "pairs": pairs},
            )
        )
    return out


def time_flags(repeats: int) -> list[dict[str, Any]]:
    """Median seconds per evaluation for every fleet and flag set (alternating the sets)."""
    kernels = {}
    with tempfile.TemporaryDirectory() as tmp:
        old = os.environ.get("PURSUIT_NLP_CACHE")
        os.environ["PURSUIT_NLP_CACHE"] = tmp
        try:
            for name, flags, native in FLAG_SETS:
                path = compiled.build_library(SOURCE.read_bytes(), "patch_coverage", flags, native)
                kernels[name] = None if path is None else load_kernel(path)
        finally:
            if old is None:
                os.environ.pop("PURSUIT_NLP_CACHE")
            else:
                os.environ["PURSUIT_NLP_CACHE"] = old
    rows = []
    rng = np.random.default_rng(0)
    for fleet, a in fleets():
        evaluators = {}
        for name, lib in kernels.items():
            if lib is not None:
                evaluators[name] = PatchKernel(a["axes"])
                evaluators[name].lib = lib
        times: dict[str, list[float]] = {name: [] for name in evaluators}
        values: dict[str, list[float]] = {name: [] for name in evaluators}
        n, m = a["P"].shape
        W, lams, f0s = (np.ascontiguousarray(a[k], dtype=float) for k in ("W", "lams", "f0s"))
        first, last = (np.ascontiguousarray(a[k], dtype=np.int32) for k in ("first", "last"))
        pairs = np.ascontiguousarray(a["pairs"], dtype=np.int32).reshape(-1, 2)
        H, grad = np.zeros(1), np.zeros(m * n)
        hdiag, hcross = np.zeros((n, m, m)), np.zeros((len(pairs), m, m))
        for _ in range(repeats):
            P = np.ascontiguousarray((a["P"] + rng.normal(0.0, 0.05, a["P"].shape)).ravel())
            for name, k in evaluators.items():
                t0 = time.perf_counter()
                k.invalidate()  # (a new point: nothing kept from the call before)
                k.call(P, W, lams, f0s, first, last, pairs, H, grad, hdiag, hcross)
                times[name].append(time.perf_counter() - t0)
                values[name].append(float(H[0]))
        base = np.array(values[FLAG_SETS[0][0]])
        for name in evaluators:
            rel = float(np.max(np.abs(np.array(values[name]) - base) / np.abs(base)))
            rows.append(
                {
                    "fleet": fleet,
                    "flags": name,
                    "ms": 1e3 * float(np.median(times[name])),
                    "rel": rel,
                }
            )
        for name in kernels:
            if name not in evaluators:
                rows.append(
                    {"fleet": fleet, "flags": name, "ms": float("nan"), "rel": float("nan")}
                )
    return rows


def time_generated(repeats: int) -> list[dict[str, Any]]:
    """Compile and evaluation seconds of fig4's generated objective for each flag set."""
    cc = compiled.compiler()
    if cc is None:
        return []
    sc = pn.load_scenario(SCENARIOS / "paper_fig4.yaml")
    obj = CoverageObjective(sc)
    funcs = coverage_derivatives(obj.quad.axes, sc.n_pursuers)
    # (as CasADi matrices: converting the 1600 weights would cost more than a call)
    args = [ca.DM(a) for a in (sc.initial_positions.T, obj.weights()[1], sc.lambdas, sc.f0s)]
    built, rows = {}, []
    with tempfile.TemporaryDirectory() as tmp:
        gen = ca.CodeGenerator("coverage.c", {"with_header": False})
        for f in funcs:
            gen.add(f)
        gen.generate(tmp + os.sep)
        src = Path(tmp) / "coverage.c"
        for flags in GENERATED_FLAG_SETS:
            lib = Path(tmp) / f"lib{len(built)}.so"
            spent = []
            for _ in range(3):
                t0 = time.perf_counter()
                cmd = [cc, *flags, "-fPIC", "-shared", str(src), "-o", str(lib), "-lm"]
                subprocess.run(cmd, check=True, capture_output=True)
                spent.append(time.perf_counter() - t0)
            fs = [ca.external(f.name(), str(lib)) for f in funcs]
            built[" ".join(flags)] = (fs, float(np.median(spent)))
        times: dict[str, list[float]] = {name: [] for name in built}
        outputs: dict[str, np.ndarray] = {}
        for _ in range(repeats):
            for name, (fs, _) in built.items():
                t0 = time.perf_counter()
                out = [x for f in fs for x in f.call(args)]  # (call: always a list)
                times[name].append(time.perf_counter() - t0)
                outputs[name] = np.concatenate([x.full().ravel() for x in out])
        base = outputs[" ".join(GENERATED_FLAG_SETS[0])]
        for name, (_, compile_s) in built.items():
            ms = 1e3 * float(np.median(times[name]))
            rel = float(np.max(np.abs(outputs[name] - base)) / np.max(np.abs(base)))
            rows.append({"flags": name, "compile_s": compile_s, "ms": ms, "rel": rel})
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--repeats", type=int, default=15, help="evaluations per fleet and flag set"
    )
    args = parser.parse_args()
    warnings.simplefilter("ignore")
    for r in time_flags(args.repeats):
        note = "refused by the compiler" if np.isnan(r["ms"]) else f"values within {r['rel']:.1e}"
        print(f"{r['fleet']:26s} {r['flags']:18s} {r['ms']:8.2f} ms  ({note})")
    print("CasADi's generated code of fig4's objective:")
    for r in time_generated(args.repeats):
        print(
            f"  {r['flags']:22s} compiled in {r['compile_s']:5.2f} s; value, gradient and "
            f"Hessian in {r['ms']:6.3f} ms (values within {r['rel']:.1e})"
        )


if __name__ == "__main__":
    main()
