"""``hilstab diagnose MODEL.json MEAS.csv``: the diagnosis of issue 6 on files.

The same engine call as ``POST /api/v1/models/{id}/diagnose``; ``--json`` prints the
same report, with the augmented model inline under ``"augmented_model"`` (null when
nothing was added) instead of an id. Exit 0 whatever the verdict (a diagnosis that
finds nothing is a result, not a failure); 2 for bad usage or bad input.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping
from typing import Any

from app.cli import figures
from app.cli.common import (
    EXIT_OK,
    add_json_flag,
    add_measurement_options,
    emit,
    load_measurement_file,
    load_model_file,
    table,
)
from app.engine.diagnose import ALL_KINDS, diagnose


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "diagnose", help="trace a model's misfit to a measurement to named effects",
        description="Compare MODEL.json with the measurement MEAS.csv (or .json) on their shared channels, test "
        "the residual against the noise, name the effects the model lacks (delays, lags, gains, modes, "
        "level dependence), add them and report the error before and after and the new b_max.",
    )
    p.add_argument("model", metavar="MODEL.json", help="model file ('-' for stdin)")
    p.add_argument("measurement", metavar="MEAS.csv", help="measurement: long CSV or the JSON upload body")
    p.add_argument("--effects", nargs="+", choices=ALL_KINDS, metavar="KIND",
                   help=f"effect kinds to consider (all by default): {', '.join(ALL_KINDS)}")
    p.add_argument("--max-effects", type=int, help="most effects to accept (default 4)")
    p.add_argument("--n-averages", type=int, help="averages behind a coherence column")
    p.add_argument("--pade-order", type=int, default=4, help="Pade order of each delay in the augmented model")
    add_measurement_options(p)
    figures.add_plot_flag(p)
    add_json_flag(p)
    p.set_defaults(func=cmd_diagnose)


def diagnose_files(args: argparse.Namespace) -> dict[str, Any]:
    sys_ = load_model_file(args.model)
    fds = load_measurement_file(args.measurement, None, args)
    rep = diagnose(sys_, fds, effects=args.effects, max_effects=args.max_effects, n_averages=args.n_averages,
                   pade_order=args.pade_order)
    return rep.to_dict(inline_model=True)


def _human(r: Mapping[str, Any]) -> str:
    t = r["residual_test"]
    lines = [
        f"noise level (NRMSE) {r['noise_level']:.4g} ({r['noise_source']}); residual: reduced chi-square "
        f"{t['statistic']:.4g} (p = {t['p_value']:.3g}), whiteness p = {t['whiteness_p_value']:.3g}",
        f"error before: NRMSE {r['error_before']['nrmse']:.4g}, {r['error_before']['db_rms']:.3g} dB rms, "
        f"{r['error_before']['phase_rms_deg']:.3g} deg rms",
    ]
    for k, e in enumerate(r["effects"], start=1):
        params = ", ".join(f"{n}={v:.5g}" if isinstance(v, float) else f"{n}={v}"
                           for n, v in e["parameters"].items() if not isinstance(v, list))
        lines.append(f"{k}. {e['kind']} ({params}): NRMSE after {e['error_after']['nrmse']:.4g}")
        lines.append(f"   {e['evidence']}")
    lines.append(f"error after: NRMSE {r['error_after']['nrmse']:.4g}")
    lines.append(f"verdict: {r['verdict']}")
    imp = r["impact"]
    if imp["b_max_before"] is not None or imp["b_max_after"] is not None:
        lines.append(table(["", "b_max"], [["before", imp["b_max_before"]], ["after", imp["b_max_after"]]]))
    if imp.get("b_max_note"):
        lines.append(f"b_max: {imp['b_max_note']}")
    if r["rejected"]:
        lines.append(f"{len(r['rejected'])} candidate(s) rejected (see --json for scores and reasons)")
    return "\n".join(lines)


def cmd_diagnose(args: argparse.Namespace) -> int:
    result = diagnose_files(args)
    emit(result, args.json, _human)
    if args.plot:
        fds = load_measurement_file(args.measurement, None, args)
        figures.save(figures.diagnosis_figure(load_model_file(args.model), result, fds), args.plot)
    return EXIT_OK
