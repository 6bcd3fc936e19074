"""File-based model verbs: ``hilstab poles MODEL.json`` and ``hilstab frf MODEL.json``.

They run the same engine code as ``GET /api/v1/models/{id}/poles`` and
``POST /api/v1/models/{id}/frequency-response`` and print the same JSON with ``--json``.
"""

from __future__ import annotations

import argparse
import csv
import io
import sys
from collections.abc import Mapping
from typing import Any

import numpy as np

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
    table,
)
from app.cli.identification import units_option
from app.engine.core import frequency
from app.engine.core.statespace import pole_report


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "poles", help="poles of a model file (natural frequency, damping)",
        description="Every pole of MODEL.json (the POST /api/v1/models body) with omega_n and zeta, "
        "sorted by natural frequency.",
    )
    p.add_argument("model", metavar="MODEL.json", help="model file ('-' for stdin)")
    p.add_argument("--require-stable", action="store_true", help="exit 1 if any pole has Re >= 0")
    add_json_flag(p)
    p.set_defaults(func=cmd_poles)

    f = subparsers.add_parser(
        "frf", help="frequency response of a model file",
        description="G(j omega) of MODEL.json on a grid (--omega-min/--omega-max/--points) or at listed "
        "frequencies (--omega). Prints the long CSV format (omega_rad_s,output,input,real,imag,magnitude,"
        "phase_deg; it uploads as a measurement) or, with --json, the API's frequency-response shape.",
    )
    f.add_argument("model", metavar="MODEL.json", help="model file ('-' for stdin)")
    f.add_argument("--omega-min", type=float, help="grid start, rad/s")
    f.add_argument("--omega-max", type=float, help="grid end, rad/s")
    f.add_argument("--points", type=int, help="grid points")
    f.add_argument("--spacing", choices=["log", "linear"], default="log",
                   help="grid spacing between --omega-min and --omega-max (default log)")
    f.add_argument("--omega", type=float, nargs="+", metavar="W", help="explicit frequencies, rad/s")
    f.add_argument("--outputs", nargs="+", metavar="NAME", help="outputs to keep (all by default)")
    f.add_argument("--inputs", nargs="+", metavar="NAME", help="inputs to keep (all by default)")
    f.add_argument("--overlay", metavar="MEAS", help="with --plot: a measurement file drawn over the model (its "
                   "units checked against the model's first: the answer's units_check, the message on stderr)")
    f.add_argument("--units", type=units_option, help="with --overlay: units of the measurement file's numbers, JSON, "
                   'e.g. {"length": "mm"} (default: the units in a JSON file, else m and N)')
    add_measurement_options(f)
    add_json_flag(f)
    figures.add_plot_flag(f)
    f.set_defaults(func=cmd_frf)


def poles_result(model_path: str) -> dict[str, Any]:
    return pole_report(load_model_file(model_path))


def cmd_poles(args: argparse.Namespace) -> int:
    result = poles_result(args.model)

    def human(r: Mapping[str, Any]) -> str:
        rows = [[p["real"], p["imag"], p["omega_n_rad_s"], p["omega_n_rad_s"] / (2 * np.pi), p["zeta"]]
                for p in r["poles"]]
        head = table(["real", "imag", "omega_n_rad_s", "f_n_Hz", "zeta"], rows)
        return f"{head}\n{r['n_states']} poles; {'stable' if r['stable'] else 'UNSTABLE'}"

    emit(result, args.json, human)
    if args.require_stable and not result["stable"]:
        print("hilstab poles: the model is unstable (a pole has Re >= 0)", file=sys.stderr)
        return EXIT_CHECK_FAILED
    return EXIT_OK


def grid_from_args(args: argparse.Namespace) -> np.ndarray:
    grid = [args.omega_min, args.omega_max, args.points]
    if args.omega is not None:
        if any(v is not None for v in grid):
            raise CliError("give either --omega or --omega-min/--omega-max/--points, not both")
        return np.asarray(args.omega, dtype=np.float64)
    if any(v is None for v in grid):
        raise CliError("give --omega-min, --omega-max and --points (or --omega W ...)")
    return frequency.frequency_grid(args.omega_min, args.omega_max, args.points, args.spacing)


def overlay_in_model_units(sys_: Any, args: argparse.Namespace) -> tuple[list[Any], dict[str, Any]]:
    """The ``--overlay`` measurement (read in ``--units``, as diagnose, compare and identify read theirs)
    converted to the model's units for the plot, and the units check of the model against it."""
    from dataclasses import replace

    from app.engine.core.statespace import response_unit_factor
    from app.engine.identification.units_check import units_check

    fds = load_measurement_file(args.overlay, args.units, args)
    uc = units_check(sys_, fds).to_dict()
    out = []
    for fd in fds:
        k = response_unit_factor(sys_.units, fd.units)  # model units -> the measurement's
        out.append(replace(fd, response=fd.response / k, std=None if fd.std is None else fd.std / k,
                           units=dict(sys_.units)))
    return out, uc


def cmd_frf(args: argparse.Namespace) -> int:
    sys_ = load_model_file(args.model)
    omega = grid_from_args(args)
    if args.units is not None and not args.overlay:
        raise CliError("--units gives the units of the --overlay measurement; it needs --overlay MEAS")
    result = frequency.response(sys_, omega, args.outputs, args.inputs).to_dict()
    overlay: list[Any] = []
    if args.overlay:
        overlay, uc = overlay_in_model_units(sys_, args)
        result["units_check"] = uc
        if not uc["consistent"]:
            print(f"hilstab frf: {uc['message']}" + (f"\nfix: {uc['fix']}" if uc.get("fix") else ""), file=sys.stderr)

    def human(r: Mapping[str, Any]) -> str:
        out = io.StringIO()
        w = csv.writer(out, lineterminator="\n")
        w.writerow(["omega_rad_s", "output", "input", "real", "imag", "magnitude", "phase_deg"])
        for ch in r["channels"]:
            for k, om in enumerate(r["omega_rad_s"]):
                w.writerow([repr(om), ch["output"], ch["input"], repr(ch["real"][k]), repr(ch["imag"][k]),
                            repr(ch["magnitude"][k]), repr(ch["phase_deg"][k])])
        return out.getvalue()

    emit(result, args.json, human)
    if args.plot:
        figures.save(figures.bode(result, sys_.units, overlay), args.plot)
    return EXIT_OK
