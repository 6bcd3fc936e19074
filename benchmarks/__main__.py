"""Run the benchmarks: ``python -m benchmarks [TOPIC ...] [--json] [--repeat N]``.

Discovers ``benchmarks/bench_*.py``, times each case's hilstab call and its reference
(python-control) in the same run (best of ``repeat`` after a warm-up) and prints a table
with the ratio reference / ours (> 1: hilstab is faster).
"""

from __future__ import annotations

import argparse
import importlib
import json
import pkgutil
import platform
import sys
import time
from collections.abc import Callable
from typing import Any

import benchmarks
from benchmarks import Case


def topics() -> list[str]:
    return sorted(m.name[len("bench_"):] for m in pkgutil.iter_modules(benchmarks.__path__) if m.name.startswith("bench_"))


def best_time(fn: Callable[[], Any], repeat: int) -> tuple[float, Any]:
    result = fn()  # warm-up (imports, caches) and the answer to compare
    best = float("inf")
    for _ in range(max(1, repeat)):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return best, result


def run_case(topic: str, case: Case, repeat: int | None) -> dict[str, Any]:
    n = repeat if repeat is not None else case.repeat
    ours_s, ours_out = best_time(case.ours, n)
    row: dict[str, Any] = {"topic": topic, "case": case.name, "ours_s": ours_s, "reference": None,
                           "reference_s": None, "ratio": None, "discrepancy": None}
    if case.reference is not None:
        ref_s, ref_out = best_time(case.reference, n)
        if isinstance(ref_out, Exception):
            # a reference that fails has no time to compare with: say so instead of a ratio
            row.update(reference=f"{case.reference_name} FAILED ({type(ref_out).__name__})")
        else:
            row.update(reference=case.reference_name, reference_s=ref_s,
                       ratio=ref_s / ours_s if ours_s > 0 else None)
        if case.compare is not None:
            row["discrepancy"] = float(case.compare(ours_out, ref_out))
    return row


def format_table(rows: list[dict[str, Any]]) -> str:
    headers = ["topic", "case", "hilstab [s]", "reference", "reference [s]", "ratio ref/ours", "discrepancy"]
    cells = [headers]
    for r in rows:
        cells.append([
            r["topic"], r["case"], f"{r['ours_s']:.4f}", r["reference"] or "-",
            "-" if r["reference_s"] is None else f"{r['reference_s']:.4f}",
            "-" if r["ratio"] is None else f"{r['ratio']:.1f}x",
            "-" if r["discrepancy"] is None else f"{r['discrepancy']:.1e}",
        ])
    widths = [max(len(c[k]) for c in cells) for k in range(len(headers))]
    lines = ["  ".join(c.ljust(w) if k < 2 else c.rjust(w) for k, (c, w) in enumerate(zip(row, widths, strict=True)))
             for row in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    available = topics()
    parser = argparse.ArgumentParser(prog="python -m benchmarks", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("topics", nargs="*", metavar="TOPIC", help=f"topics to run (default all: {', '.join(available)})")
    parser.add_argument("--json", action="store_true", help="print the rows as JSON")
    parser.add_argument("--repeat", type=int, default=None, help="timed runs per callable (default per case)")
    parser.add_argument("--list", action="store_true", help="list the topics and exit")
    parser.add_argument("--blas-threads", type=int, default=1,
                        help="BLAS threads for both sides (default 1, as the service runs; 0: library default)")
    args = parser.parse_args(argv)
    def limit_blas() -> None:
        # again after each import: a BLAS loaded later (scipy's, slycot's) starts unlimited
        from app.engine.core.threads import limit_blas_threads

        limit_blas_threads(args.blas_threads)  # kept for the whole run: the restore function is not called

    if args.list:
        print("\n".join(available))
        return 0
    unknown = [t for t in args.topics if t not in available]
    if unknown:
        print(f"python -m benchmarks: unknown topic(s) {unknown}; available: {available}", file=sys.stderr)
        return 2
    rows = []
    for topic in args.topics or available:
        module = importlib.import_module(f"benchmarks.bench_{topic}")
        limit_blas()
        for case in module.cases():
            limit_blas()
            rows.append(run_case(topic, case, args.repeat))
            if not args.json:
                print(f"  ran {topic}: {case.name}", file=sys.stderr)
    if args.json:
        print(json.dumps({"python": platform.python_version(), "machine": platform.machine(),
                          "blas_threads": args.blas_threads, "rows": rows}, indent=2))
    else:
        print(format_table(rows))
        print(f"(BLAS threads: {args.blas_threads or 'library default'}; best of the repeats after a warm-up)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
