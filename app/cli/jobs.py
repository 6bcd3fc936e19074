"""``hilstab robust-bmax`` and ``hilstab milling-chart``: the long job kinds from the console.

The same work objects as ``POST /api/v1/jobs`` (:mod:`app.jobs.kinds`), run on Dask
(in-process, or ``--scheduler tcp://host:8786`` / ``HILSTAB_DASK_SCHEDULER``), with a
progress bar on stderr; ``--json`` prints the job's result.
"""

from __future__ import annotations

import argparse
import csv
import os
import re
import sys
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from app.cli import figures
from app.cli.common import (
    CliError,
    add_json_flag,
    add_rig_source,
    emit,
    load_model_file,
    load_rig_description,
    table,
)

if TYPE_CHECKING:  # app.jobs (dask, the engine) is imported by the verbs that run work
    from app.jobs.kinds import Work

_DIST = re.compile(r"^\s*(normal|lognormal|uniform|truncated_normal)\s*\(([^()]*)\)\s*$")
_ARGS = {"normal": ("mean", "std"), "lognormal": ("mean", "std"), "uniform": ("low", "high"),
         "truncated_normal": ("mean", "std", "low", "high")}


def parse_param(text: str) -> tuple[str, dict[str, Any]]:
    """``PATH=normal(MEAN,STD)`` (or lognormal, uniform(LOW,HIGH), truncated_normal(MEAN,STD,LOW,HIGH))."""
    path, sep, spec = text.partition("=")
    m = _DIST.match(spec)
    if not sep or not path.strip() or m is None:
        raise CliError(f"--param {text!r}: expected PATH=normal(MEAN,STD), lognormal(MEAN,STD), "
                       "uniform(LOW,HIGH) or truncated_normal(MEAN,STD,LOW,HIGH)")
    dist, raw = m.group(1), [v.strip() for v in m.group(2).split(",")]
    names = _ARGS[dist]
    if len(raw) != len(names):
        raise CliError(f"--param {text!r}: {dist} takes {len(names)} numbers ({', '.join(names)})")
    try:
        values = [float(v) for v in raw]
    except ValueError:
        raise CliError(f"--param {text!r}: {', '.join(names)} must be numbers") from None
    return path.strip(), {"dist": dist, **dict(zip(names, values, strict=True))}


def _run(work: Work, scheduler: str | None, label: str) -> dict[str, Any]:
    from tqdm import tqdm

    from app.jobs.executor import Executor
    from app.jobs.runner import Progress, run_work

    ex = Executor(scheduler or os.environ.get("HILSTAB_DASK_SCHEDULER") or None)
    bar = tqdm(total=work.size, desc=label, unit="item", file=sys.stderr, disable=None, leave=False)

    def progress(p: Progress) -> None:
        bar.set_postfix_str(p.stage)
        bar.n = p.done
        bar.refresh()

    try:
        return run_work(work, ex, progress)
    finally:
        bar.close()
        ex.close()


def _robust(args: argparse.Namespace) -> int:
    desc = load_rig_description(args)
    params: dict[str, Any] = {"parameters": dict(parse_param(p) for p in args.param), "samples": args.samples,
                              "seed": args.seed, "sampling": args.sampling, "output": args.output,
                              "input": args.input}
    if args.depth_limit is not None:
        params["depth_limit"] = args.depth_limit
    from app.jobs.kinds import robust_work

    work = robust_work(desc, params)
    result = _run(work, args.scheduler, "robust b_max")
    samples = result.pop("samples_table")
    if args.samples_csv:
        with open(args.samples_csv, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(samples["columns"])
            w.writerows(samples["rows"])

    def human(r: Mapping[str, Any]) -> str:
        b = r["b_max"]
        rows = [[f"P{q}", v] for q, v in b["percentiles"].items()] + [["mean", b["mean"]], ["std", b["std"]],
                                                                      ["nominal", r["nominal_b_max"]]]
        out = f"b_max [{b['unit']}] over {r['samples']} samples (seed {r['seed']}, {r['sampling']})\n"
        out += table(["", "b_max"], rows)
        if "probability_below" in r:
            out += f"\nP(b_max < {r['depth_limit']:g}) = {r['probability_below']:.4g}"
        sens = [[p, s["spearman"], s["variance_share"]] for p, s in r["sensitivity"].items()]
        return out + "\n" + table(["parameter", "spearman", "variance share"], sens)

    emit(result, args.json, human)
    if args.plot:
        figures.save(figures.robust_histogram(result), args.plot)
    return 0


def _channel(text: str | None, flag: str) -> dict[str, str] | None:
    if text is None:
        return None
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 2 or not all(parts):
        raise CliError(f"{flag} {text!r}: expected OUTPUT,INPUT (e.g. y_t,w)")
    return {"output": parts[0], "input": parts[1]}


def _milling(args: argparse.Namespace) -> int:
    sys_ = load_model_file(args.model)
    params: dict[str, Any] = {
        "milling": {"teeth": args.teeth, "K_t_N_per_mm2": args.kt, "K_r": args.kr,
                    "radial_immersion": args.immersion, "mode": args.mode,
                    "x_channel": _channel(args.x_channel, "--x-channel"),
                    "y_channel": _channel(args.y_channel, "--y-channel")},
        "spindle_speed_rpm": [args.speed_min, args.speed_max], "points": args.points, "depth_rtol": args.depth_rtol,
    }
    if args.steps is not None:
        params["steps"] = args.steps
    from app.jobs.kinds import milling_work

    result = _run(milling_work(sys_, params), args.scheduler, "milling chart")

    def human(r: Mapping[str, Any]) -> str:
        rows = [[n, d, b, m] for n, d, b, m in zip(r["spindle_speed_rpm"], r["depth_limit"], r["boundary"],
                                                   r["steps_per_period"], strict=True)]
        return table(["speed [rpm]", f"depth limit [{r['depth_unit']}]", "boundary", "steps"], rows)

    emit(result, args.json, human)
    return 0


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = sub.add_parser("robust-bmax", help="b_max percentiles and sensitivities under parameter uncertainty",
                       description="Monte Carlo (or Latin hypercube) b_max of a rig: each sample rebuilds the rig "
                                   "with the drawn parameters; runs on Dask (in-process unless --scheduler).")
    add_rig_source(p)
    p.add_argument("--param", action="append", required=True, metavar="PATH=DIST(...)",
                   help="an uncertain parameter, e.g. 'materials.aluminium.E_Pa=normal(7.17e10,2e9)'; "
                        "lognormal(MEAN,STD), uniform(LOW,HIGH), truncated_normal(MEAN,STD,LOW,HIGH); repeatable")
    p.add_argument("--samples", type=int, default=1000, help="number of samples (default 1000)")
    p.add_argument("--seed", type=int, default=0, help="seed (sample i uses SeedSequence(seed, (0, i)))")
    p.add_argument("--sampling", choices=("random", "latin_hypercube"), default="random",
                   help="independent random draws or a Latin hypercube over the parameters (default random)")
    p.add_argument("--output", default="y_t", help="b_max channel output (default y_t)")
    p.add_argument("--input", default="w", help="b_max channel input (default w)")
    p.add_argument("--depth-limit", type=float, help="report P(b_max < this), in b_max's unit (N/m)")
    p.add_argument("--samples-csv", metavar="FILE", help="write every sample to FILE as CSV")
    p.add_argument("--scheduler", metavar="URL", help="Dask scheduler, e.g. tcp://host:8786 (default in-process)")
    add_json_flag(p)
    figures.add_plot_flag(p)
    p.set_defaults(func=_robust)

    m = sub.add_parser("milling-chart", help="milling stability chart by semi-discretisation",
                       description="Depth limit per spindle speed from the Floquet multipliers of the milling "
                                   "delay equation (first-order semi-discretisation), flip or Hopf per speed.")
    m.add_argument("model", metavar="MODEL.json", help="model file ('-' for stdin)")
    m.add_argument("--teeth", type=int, required=True, help="number of teeth N")
    m.add_argument("--kt", type=float, required=True, metavar="N_PER_MM2", help="tangential coefficient K_t, N/mm^2")
    m.add_argument("--kr", type=float, required=True, help="radial-to-tangential ratio K_n/K_t")
    m.add_argument("--immersion", type=float, required=True, help="radial immersion a_e/D in (0, 1]")
    m.add_argument("--mode", choices=("up", "down"), default="down", help="up or down (climb) milling (default down)")
    m.add_argument("--x-channel", required=True, metavar="OUT,IN", help="feed-direction channel, e.g. y_t,w")
    m.add_argument("--y-channel", metavar="OUT,IN", help="normal-direction channel (omitted: rigid)")
    m.add_argument("--speed-min", type=float, required=True, metavar="RPM", help="lowest spindle speed, rev/min")
    m.add_argument("--speed-max", type=float, required=True, metavar="RPM", help="highest spindle speed, rev/min")
    m.add_argument("--points", type=int, default=100, help="speeds (default 100)")
    m.add_argument("--depth-rtol", type=float, default=0.005, help="relative bracket of each depth (default 0.005)")
    m.add_argument("--steps", type=int, help="steps per tooth period (default from the modes)")
    m.add_argument("--scheduler", metavar="URL", help="Dask scheduler, e.g. tcp://host:8786 (default in-process)")
    add_json_flag(m)
    m.set_defaults(func=_milling)
