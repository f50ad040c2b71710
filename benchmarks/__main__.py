"""``python -m benchmarks STUDY [--repeats N] [--out DIR]``; see ``benchmarks/README.md``."""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from .harness import RESULTS
from .report import write_readme
from .studies import DEFAULT_REPEATS, STUDIES


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__)
    parser.add_argument(
        "study",
        choices=[*STUDIES, "all", "report"],
        help="which study to run ('all': every one; 'report': rewrite the README only)",
    )
    parser.add_argument(
        "--repeats",
        type=int,
        default=None,
        help="timed runs per configuration (default: 5, 3 for scale)",
    )
    parser.add_argument(
        "--out", type=Path, default=RESULTS, help=f"output folder (default: {RESULTS})"
    )
    args = parser.parse_args(argv)
    if args.repeats is not None and args.repeats < 1:
        parser.error("--repeats must be at least 1")
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    names = list(STUDIES) if args.study == "all" else [] if args.study == "report" else [args.study]
    t_all = time.perf_counter()
    for name in names:
        repeats = args.repeats if args.repeats is not None else DEFAULT_REPEATS[name]
        t0 = time.perf_counter()
        print(f"== {name} ({repeats} repeats) ==", file=sys.stderr, flush=True)
        data = STUDIES[name](repeats, out)
        for t in data.get("targets", []):
            mark = "reported" if t["passed"] is None else ("pass" if t["passed"] else "FAIL")
            print(f"  {mark:8s} {t['target']}: {t['measured']:.4g} ({t['limit']})")
        print(f"== {name}: {time.perf_counter() - t0:.0f} s ==", file=sys.stderr, flush=True)
        write_readme(out)
    path = write_readme(out)
    print(f"wrote {path}" + (f" ({time.perf_counter() - t_all:.0f} s)" if names else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
