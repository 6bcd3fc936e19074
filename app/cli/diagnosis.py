"""``hilstab diagnose (MODEL.json | --rig RIG.json | --preset NAME) MEAS.csv``: the diagnosis on files.

The same engine call as ``POST /api/v1/models/{id}/diagnose``; ``--json`` prints the
same report, with the augmented model inline under ``"augmented_model"`` (null when
nothing was added) instead of an id. With a rig (``--rig`` or ``--preset``) the model
is the rig's FE build and ``parameter_error`` may move its parameters
(``--rig-parameters``), as for a stored model built from a stored rig. The units of the
measurement (``--units``) are checked against the model's first: a pure units factor
gives the verdict "units mismatch" and the fix, never an effect (issue 13). Exit 0
whatever the verdict (a diagnosis that finds nothing is a result, not a failure); 2 for
bad usage or bad input.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping
from typing import Any

from app.cli import figures
from app.cli.common import (
    EXIT_OK,
    CliError,
    LazyChoices,
    add_json_flag,
    add_measurement_options,
    emit,
    load_measurement_file,
    load_model_file,
    load_rig_description,
    table,
)
from app.cli.identification import units_option
from app.engine.core.statespace import StateSpace
from app.engine.structure.rig import RigDescription, build_rig, list_presets

#: The effect kinds, read from the diagnosis engine (scipy.stats, ...) only when argparse needs them.
ALL_KINDS = LazyChoices("app.engine.diagnose", "ALL_KINDS")


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "diagnose", help="trace a model's misfit to a measurement to named effects",
        description="Compare MODEL.json (or the FE build of a rig: --rig RIG.json or --preset NAME) with the "
        "measurement MEAS.csv (or .json) on their shared channels, check the units, test the residual against "
        "the noise, name the effects the model lacks (delays, lags, gains, modes, level dependence, and with a "
        "rig the physical parameter errors), add them and report the error before and after and the new b_max.",
        usage="%(prog)s (MODEL.json | --rig RIG.json | --preset NAME) MEAS.csv [options]",
    )
    p.add_argument("files", nargs="+", metavar="FILE",
                   help="MODEL.json MEAS.csv, or only MEAS.csv with --rig/--preset ('-' for stdin: one of them)")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--rig", metavar="RIG.json", help="diagnose the FE build of this rig description")
    src.add_argument("--preset", help=f"diagnose the FE build of a shipped rig ({', '.join(x['name'] for x in list_presets())})")
    p.add_argument("--rig-parameters", nargs="+", metavar="PATH",
                   help="with a rig: JSON paths parameter_error may move, e.g. actuators[0].ks_N_per_m "
                   "(default: the materials' E_Pa and the actuators' ks, kp, kd)")
    p.add_argument("--units", type=units_option, help="units of the measurement file's numbers, JSON, e.g. "
                   '{"length": "mm"} (default: the units in a JSON file, else m and N)')
    p.add_argument("--effects", nargs="+", choices=ALL_KINDS, metavar="KIND",
                   help="effect kinds to consider (all by default): %(choices)s")
    p.add_argument("--max-effects", type=int, help="most effects to accept (default 4)")
    p.add_argument("--n-averages", type=int, help="averages behind a coherence column")
    p.add_argument("--pade-order", type=int, default=4, help="Pade order of each delay in the augmented model")
    add_measurement_options(p)
    figures.add_plot_flag(p)
    add_json_flag(p)
    p.set_defaults(func=cmd_diagnose)


def _sources(args: argparse.Namespace) -> tuple[StateSpace, RigDescription | None]:
    """Sort the positional files into MODEL.json and MEAS.csv; the model (a rig's build with a rig)."""
    with_rig = args.rig is not None or args.preset is not None
    want = 1 if with_rig else 2
    if len(args.files) != want:
        raise CliError("give MODEL.json MEAS.csv, or MEAS.csv with --rig RIG.json / --preset NAME"
                       f" (got {len(args.files)} file(s))")
    if args.rig_parameters and not with_rig:
        raise CliError("--rig-parameters needs a rig (--rig RIG.json or --preset NAME)")
    args.model, args.measurement = (None, args.files[0]) if with_rig else (args.files[0], args.files[1])
    if not with_rig:
        return load_model_file(args.model), None
    rig_args = argparse.Namespace(rig=args.rig, preset=args.preset)
    rig = load_rig_description(rig_args)
    return build_rig(rig).model, rig


def diagnose_files(args: argparse.Namespace) -> dict[str, Any]:
    from app.engine.diagnose import diagnose

    sys_, rig = _sources(args)
    args.model_system = sys_
    fds = load_measurement_file(args.measurement, args.units, args)
    rep = diagnose(sys_, fds, effects=args.effects, max_effects=args.max_effects, n_averages=args.n_averages,
                   pade_order=args.pade_order, rig=rig, rig_parameters=args.rig_parameters)
    return rep.to_dict(inline_model=True)


def _human(r: Mapping[str, Any]) -> str:
    t = r["residual_test"]
    uc = r.get("units_check") or {}
    head = [str(uc["message"]), f"fix: {uc['fix']}" if uc.get("fix") else ""] if uc and not uc["consistent"] else []
    lines = [*[h for h in head if h],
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
    for d in r.get("dropped") or []:
        name = d["parameters"].get("parameter") if d["kind"] == "parameter_error" else None
        lines.append(f"dropped: {d['kind']}{f' ({name})' if name else ''}: {d['reason']}")
    lines += [f"note: {n}" for n in r.get("notes") or []]
    if r["rejected"]:
        lines.append(f"{len(r['rejected'])} candidate(s) rejected (see --json for scores and reasons)")
    return "\n".join(lines)


def cmd_diagnose(args: argparse.Namespace) -> int:
    result = diagnose_files(args)
    emit(result, args.json, _human)
    if args.plot:
        fds = load_measurement_file(args.measurement, args.units, args)
        figures.save(figures.diagnosis_figure(args.model_system, result, fds), args.plot)
    return EXIT_OK
