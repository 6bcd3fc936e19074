"""``hilstab rig calibrate (--preset NAME | RIG.json) --measurement MEAS.csv --parameters PATH ...``.

The calibration of ``POST /api/v1/rigs/{id}/calibrate`` with a ``measurement_id``, on files
(issue 13): the rig parameters are fitted to the measured FRF, weighted by its noise, after a
units check; ``--json`` prints the API's fields with the calibrated rig document under
``"rig"`` (nothing is stored, so there is no id). Exit 0 on a fit, 2 on bad input (a units
mismatch included: the message names the likely units and the ``--units`` fix).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Mapping
from typing import Any

from app.cli.common import (
    EXIT_OK,
    CliError,
    add_json_flag,
    add_measurement_options,
    add_rig_source,
    emit,
    load_measurement_file,
    load_rig_description,
    table,
)
from app.cli.identification import units_option


def _bounds(text: str) -> dict[str, list[float]]:
    try:
        value = json.loads(text)
    except json.JSONDecodeError:
        raise argparse.ArgumentTypeError('--bounds takes JSON such as {"materials.al.E_Pa": [6e10, 8e10]}') from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError('--bounds takes a JSON object {"path": [lower, upper]}')
    return value


def register_calibrate(verbs: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    c = verbs.add_parser(
        "calibrate", help="fit rig parameters to a measured FRF",
        description="Fit the listed parameters of a rig description (or a shipped preset) to the measured "
        "frequency response MEAS on every channel the rig's model shares with it, weighted by the measurement's "
        "noise (its std column, or estimated); prints the NRMSE before and after, each value with its 95 % "
        "interval, the correlations and the pairs the data cannot tell apart. The units are checked first.")
    add_rig_source(c)
    c.add_argument("--measurement", required=True, metavar="MEAS", help="measurement file (CSV, UFF 58, .mat, JSON)")
    c.add_argument("--parameters", required=True, nargs="+", metavar="PATH",
                   help="JSON paths to fit, e.g. materials.aluminium.E_Pa actuators[0].kd_Ns_per_m")
    c.add_argument("--bounds", type=_bounds, metavar="JSON",
                   help='{"path": [lower, upper]} in SI (default: a factor 2 either way)')
    c.add_argument("--units", type=units_option, help="units of the measurement file's numbers, JSON, e.g. "
                   '{"length": "mm"} (default: the units in a JSON file, else m and N)')
    c.add_argument("--n-averages", type=int, help="averages behind a coherence column")
    c.add_argument("--max-evaluations", type=int, default=200, help="most rig builds (default 200)")
    add_measurement_options(c)
    add_json_flag(c)
    c.set_defaults(func=cmd_rig_calibrate)


def calibrate_result(args: argparse.Namespace) -> dict[str, Any]:
    from app.engine.structure.calibrate import calibrate_frf  # scipy.optimize: imported when used

    desc = load_rig_description(args)
    fds = load_measurement_file(args.measurement, args.units, args)
    if args.max_evaluations < 1:
        raise CliError("--max-evaluations must be at least 1")
    res = calibrate_frf(desc, fds, args.parameters, bounds=args.bounds, max_evaluations=args.max_evaluations,
                        n_averages=args.n_averages)
    return {"rig": res.rig.to_dict(), "previous_rig_id": None, **res.to_dict()}


def _human(r: Mapping[str, Any]) -> str:
    f = r["frf_fit"]
    lines = [f"NRMSE {f['nrmse_before']:.4g} -> {f['nrmse_after']:.4g} on {f['n_points']} points "
             f"(noise {f['noise_source']}), {r['n_evaluations']} rig builds", "",
             table(["parameter", "initial", "value", "std", "ci95_low", "ci95_high", "change_%"],
                   [[p["path"], p["initial"], p["value"], p["std"], p["ci95_low"], p["ci95_high"],
                     100.0 * p["relative_change"]] for p in r["parameters"]])]
    if len(r["parameters"]) > 1:
        names = f["correlation"]["parameters"]
        lines += ["", table(["correlation", *names], [[n, *row] for n, row in zip(names, f["correlation"]["matrix"],
                                                                                   strict=True)])]
    lines += [f"warning: {w}" for w in f["warnings"]]
    return "\n".join(lines)


def cmd_rig_calibrate(args: argparse.Namespace) -> int:
    emit(calibrate_result(args), args.json, _human)
    return EXIT_OK
