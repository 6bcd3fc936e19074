"""File-based identification verbs: ``hilstab identify MEAS.csv`` and ``hilstab compare``.

They run the same engine code as ``POST /api/v1/measurements/{id}/identify`` and
``/compare`` and print the same JSON with ``--json`` (``model_id`` is null: nothing is
stored; ``--save MODEL.json`` writes the model as a ``POST /api/v1/models`` body).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from app.cli import figures
from app.cli.common import (
    EXIT_CHECK_FAILED,
    EXIT_OK,
    CliError,
    add_json_flag,
    add_measurement_options,
    emit,
    load_measurement_file,
    load_model_file,
    read_json,
    table,
)

#: :data:`app.engine.identification.identify.DEFAULT_MAX_ORDER`, written out here because the
#: identification engine imports scipy.optimize and ``--max-order`` shows the default whenever
#: the parser is built; tests/cli/test_startup.py checks that both agree.
DEFAULT_MAX_ORDER = 20


def _order(text: str) -> int | str:
    if text == "auto":
        return text
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--order takes an integer or 'auto', not {text!r}") from None


def units_option(text: str) -> dict[str, str]:
    """The ``--units`` JSON of every verb that reads a measurement file."""
    try:
        value = json.loads(text)
    except json.JSONDecodeError:
        raise argparse.ArgumentTypeError('--units takes JSON such as {"length": "mm"}') from None
    if not isinstance(value, dict) or not all(isinstance(v, str) for v in value.values()):
        raise argparse.ArgumentTypeError('--units takes a JSON object of strings such as {"length": "mm"}')
    return value


def _selection(p: argparse.ArgumentParser) -> None:
    p.add_argument("--outputs", nargs="+", metavar="NAME", help="measured outputs to use (all by default)")
    p.add_argument("--inputs", nargs="+", metavar="NAME", help="measured inputs to use (all by default)")
    p.add_argument("--omega-min", type=float, metavar="RAD_S", help="lower end of the band, rad/s")
    p.add_argument("--omega-max", type=float, metavar="RAD_S", help="upper end of the band, rad/s")
    p.add_argument("--excitation-level", type=float, help="which excitation level, for a file with several")
    p.add_argument("--units", type=units_option, help='units of the measurement file\'s numbers, JSON, e.g. '
                   '{"length": "mm", "force": "N"} (default m, N; checked against the model where there is one)')
    add_measurement_options(p)


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "identify", help="identify a state-space model from a measured FRF file",
        description="Fit a stable continuous-time state-space model of the given order (or 'auto') to every "
        "chosen channel of MEAS.csv (the long CSV format, or the measurement JSON body) at once: relaxed vector "
        "fitting with common poles, then weighted nonlinear least squares. Prints the fit report (the "
        "API's 'fit'). Exit 1 with --strict when the report has warnings.",
    )
    p.add_argument("measurement", metavar="MEAS.csv", help="measurement file ('-' for stdin CSV)")
    p.add_argument("--order", type=_order, required=True, help="number of states, or 'auto'")
    _selection(p)
    p.add_argument("--weighting", choices=["auto", "std", "relative", "estimated", "none"], default="auto",
                   help="least-squares weights: std (1/std from the std or coherence column), relative (1/|G|, "
                   "floored at 1 %% of the peak), estimated (from the data's noise), none; auto: std when the file "
                   "has the columns, else relative (default auto)")
    p.add_argument("--state-form", choices=["modal", "measured_outputs"], default="modal",
                   help="measured_outputs: states = outputs, C = I (eq. 5.19/5.20)")
    p.add_argument("--velocity-outputs", action="store_true", help="add outputs d<name> = C A x (C B = 0)")
    p.add_argument("--relative-degree", type=int, choices=[1, 2], help="2: C B = 0 (implied by --velocity-outputs)")
    p.add_argument("--max-order", type=int, default=DEFAULT_MAX_ORDER,
                   help=f"highest order accepted and tried by 'auto' (default {DEFAULT_MAX_ORDER})")
    p.add_argument("--criterion", choices=["bic", "aic"], default="bic", help="information criterion for 'auto'")
    p.add_argument("--n-averages", type=float, help="averages behind the coherence column")
    p.add_argument("--name", help="name written into --save (default: file stem + order)")
    p.add_argument("--save", metavar="MODEL.json", help="write the model as a POST /api/v1/models body (it states the "
                   "units it was fitted in: the measurement's, see --units)")
    p.add_argument("--reference", metavar="MODEL.json", help="a model of the same system (an FE build, say) to check "
                   "the measurement's units against before fitting")
    p.add_argument("--strict", action="store_true", help="exit 1 when the fit report has warnings")
    add_json_flag(p)
    figures.add_plot_flag(p)
    p.set_defaults(func=cmd_identify)

    c = subparsers.add_parser(
        "compare", help="compare model files with a measured FRF file (Figure 5.13)",
        description="The fit figures (NRMSE, fit %, dB and phase RMS, per channel) of every MODEL.json on the "
        "channels all of them share with MEAS.csv, in one band, and with --json the Bode overlay data; the "
        "same as POST /api/v1/measurements/{id}/compare.",
    )
    c.add_argument("measurement", metavar="MEAS.csv", help="measurement file")
    c.add_argument("models", metavar="MODEL.json", nargs="+", help="model files")
    _selection(c)
    add_json_flag(c)
    figures.add_plot_flag(c)
    c.set_defaults(func=cmd_compare)


def _load(args: argparse.Namespace) -> Any:
    from app.engine.identification.identify import pick_level

    sets = load_measurement_file(args.measurement, args.units, args)
    return pick_level(sets, args.excitation_level)


def identify_result(args: argparse.Namespace) -> dict[str, Any]:
    from app.engine.identification.identify import identify
    from app.engine.identification.units_check import units_check

    fd = _load(args)
    if args.max_order < 1:
        raise CliError("--max-order must be at least 1")
    res = identify(
        fd, args.order, outputs=args.outputs, inputs=args.inputs, omega_min_rad_s=args.omega_min,
        omega_max_rad_s=args.omega_max, weighting=args.weighting, state_form=args.state_form,
        velocity_outputs=args.velocity_outputs, relative_degree=args.relative_degree, max_order=args.max_order,
        criterion=args.criterion, n_averages=args.n_averages,
    )
    stem = Path(args.measurement).stem if args.measurement != "-" else "measurement"
    name = args.name or f"{stem} identified order {res.order}"
    fit = res.fit_dict()
    if args.reference:
        fit["units_check"] = units_check(load_model_file(args.reference), [fd]).to_dict()
    model = {"name": name, **res.model.to_dict(),
             "meta": {"identification": {"fit": fit, "units": dict(res.model.units)}}}
    return {"model_id": None, "model": model, "fit": fit}


def cmd_identify(args: argparse.Namespace) -> int:
    result = identify_result(args)
    if args.save:
        try:
            Path(args.save).write_text(json.dumps(result["model"], indent=1, allow_nan=False) + "\n", encoding="utf-8")
        except OSError as exc:
            raise CliError(f"{args.save}: {exc.strerror}") from None

    def human(r: Mapping[str, Any]) -> str:
        f = r["fit"]
        uc = f.get("units_check") or {}
        lines = [f"{uc['message']}", ""] if uc and not uc["consistent"] else []
        lines += [
            f"order {f['order']} ({f['state_form']} form), {f['n_params']} parameters, weighting {f['weighting']}, "
            f"{'converged' if f['converged'] else 'NOT converged'} in {f['iterations']} iterations",
            f"NRMSE {f['nrmse']:.4g} (noise level {f['noise_level']:.4g}), fit {f['fit_percent']:.2f} %, "
            f"{f['db_rms']:.3g} dB RMS, {f['phase_rms_deg']:.3g} deg RMS",
            f"fitted in {(f.get('units') or {}).get('length', 'm')}/{(f.get('units') or {}).get('force', 'N')} "
            "(the measurement's declared units; --units to change them)",
            "",
            table(["output", "input", "nrmse", "fit_percent", "db_rms", "phase_rms_deg"],
                  [[c["output"], c["input"], c["nrmse"], c["fit_percent"], c["db_rms"], c["phase_rms_deg"]]
                   for c in f["per_channel"]]),
            "",
            table(["omega_n_rad_s", "f_n_Hz", "zeta", "real"],
                  [[p["omega_n_rad_s"], p["omega_n_rad_s"] / 6.283185307179586, p["zeta"], p["real"]]
                   for p in f["poles"]]),
        ]
        if f["candidates"]:
            lines += ["", table(["order", "n_params", "nrmse", "chi2_per_dof", "bic", "converged"],
                                [[c["order"], c["n_params"], c["nrmse"], c["chi2_per_dof"], c["bic"], c["converged"]]
                                 for c in f["candidates"]])]
        lines += [""] + [f"warning: {w}" for w in f["warnings"]]
        return "\n".join(lines).rstrip()

    emit(result, args.json, human)
    if args.plot:
        figures.save(figures.identify_figure(_load(args), result, args), args.plot)
    if args.strict and result["fit"]["warnings"]:
        print(f"hilstab identify: the fit report has {len(result['fit']['warnings'])} warning(s)", file=sys.stderr)
        return EXIT_CHECK_FAILED
    return EXIT_OK


def compare_result(args: argparse.Namespace) -> dict[str, Any]:
    from app.engine.identification.compare import compare

    fd = _load(args)
    models, names, counts = [], [], []
    for k, path in enumerate(args.models):
        models.append(load_model_file(path))
        raw = read_json(path)
        name = raw.get("name") if isinstance(raw.get("name"), str) else Path(path).stem
        if name in names:
            name = f"{name} ({k + 1})"
        names.append(name)
        ident = (raw.get("meta") or {}).get("identification") or {}
        n = (ident.get("fit") or {}).get("n_params") if isinstance(ident, dict) else None
        counts.append(n if isinstance(n, int) else None)
    res = compare(fd, models, names=names, outputs=args.outputs, inputs=args.inputs,
                  omega_min_rad_s=args.omega_min, omega_max_rad_s=args.omega_max, n_params=counts)
    return {"measurement_id": None, **res.to_dict()}


def cmd_compare(args: argparse.Namespace) -> int:
    result = compare_result(args)

    def human(r: Mapping[str, Any]) -> str:
        rows = [[m["name"], m["nrmse"], m["fit_percent"], m["db_rms"], m["phase_rms_deg"], m["n_params"] or "-"]
                for m in r["models"]]
        band = r["band_rad_s"]
        noise = r["noise_level"]
        head = (f"{len(r['channels'])} channel(s), {band[0]:g}-{band[1]:g} rad/s"
                + (f", noise level {noise:.4g}" if noise is not None else ""))
        uc = r.get("units_check") or {}
        warn = [uc["message"], ""] if uc and not uc["consistent"] else []
        return "\n".join([*warn, head, "", table(["model", "nrmse", "fit_percent", "db_rms", "phase_rms_deg",
                                                  "n_params"], rows), "", f"best: {r['best']}"])

    emit(result, args.json, human)
    if args.plot:
        figures.save(figures.fit(result, _load(args).units, "comparison: data and models"), args.plot)
    return EXIT_OK
