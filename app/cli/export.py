"""Files out: ``hilstab export FILE --format ...`` and ``hilstab controller discretize``.

``export`` writes a model file (MODEL.json) as MATLAB ``.mat``, a python-control ``.py``
or JSON, or a measurement file (any format ``read_measurement`` reads: long or wide
CSV, UFF 58, ``.mat``) as UFF 58, long CSV or wide CSV; the same engine writers as
``GET /api/v1/models/{id}/export`` and ``/measurements/{id}/export``.

``controller discretize`` samples a controller (the ``GET /api/v1/controllers/{id}``
answer, or ``{"K"}`` / ``{"A", "B", "C", "D"}`` with ``inputs`` and ``outputs``) for the
real-time target and, with ``--out-dir``, writes the C99 pair, the matrices as JSON and
as ``.mat``; ``--json`` prints the report of ``POST /api/v1/controllers/{id}/discretize``.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from app.cli.common import (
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
from app.engine.io.export import (
    MEASUREMENT_FORMATS,
    MODEL_FORMATS,
    export_measurement,
    export_model,
)


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    e = subparsers.add_parser(
        "export", help="write a model as .mat / python-control / JSON, or a measurement as UFF 58 / CSV",
        description="Model formats: " + ", ".join(MODEL_FORMATS) + " (FILE is MODEL.json). Measurement formats: "
        + ", ".join(MEASUREMENT_FORMATS) + " (FILE is a measurement in any format hilstab reads, so this also "
        "converts UFF 58 or .mat to CSV).")
    e.add_argument("file", metavar="FILE", help="MODEL.json, or a measurement file")
    e.add_argument("--format", required=True, choices=[*MODEL_FORMATS, *MEASUREMENT_FORMATS],
                   help="the output format: a model format for MODEL.json, a measurement format for a measurement")
    e.add_argument("-o", "--output", metavar="OUT", help="output file (default: stdout)")
    e.add_argument("--name", help="model name written into the export (default: the file's name or stem)")
    e.add_argument("--units", type=_units, help='measurement: units of the file\'s numbers, JSON, e.g. {"length": "mm"}')
    add_measurement_options(e)
    e.set_defaults(func=cmd_export)

    c = subparsers.add_parser("controller", help="controller files (discretize for the real-time target)",
                              description="Controller files for the real-time target: discretize samples a "
                              "controller, checks the sampled loop and writes C99 code.")
    verbs = c.add_subparsers(dest="controller_command", metavar="VERB", required=True)
    d = verbs.add_parser(
        "discretize", help="discrete-time controller, its sampled loop's b_max and C99 code",
        description="Sample CONTROLLER.json at --sample-time by tustin, zoh or prewarp; with --model close the "
        "loop around the zero-order-hold sampled plant with one sample of computation delay and report "
        "stability and b_max against the continuous loop; --out-dir writes PREFIX.h, PREFIX.c, PREFIX.json and "
        "PREFIX.mat.")
    d.add_argument("controller", metavar="CONTROLLER.json", help="a GET /api/v1/controllers/{id} answer, or "
                   '{"K": ...} / {"A", "B", "C", "D"} with "inputs" and "outputs"')
    d.add_argument("--sample-time", type=float, required=True, metavar="S", help="sample time T, s")
    d.add_argument("--method", choices=["tustin", "zoh", "prewarp"], default="tustin",
                   help="tustin (bilinear), zoh (zero-order hold) or prewarp (tustin exact at --prewarp); "
                   "default tustin")
    d.add_argument("--prewarp", type=float, metavar="RAD_S", help="prewarp frequency (method prewarp), rad/s")
    d.add_argument("--model", metavar="MODEL.json", help="the plant, for the sampled loop")
    d.add_argument("--cutting-output", default="y_t", help="tool output of the cutting channel (default y_t)")
    d.add_argument("--cutting-input", default="w", help="cutting-force input (default w)")
    d.add_argument("--delay-samples", type=int, choices=[0, 1], default=1,
                   help="samples between reading y and applying u (default 1)")
    d.add_argument("--prefix", default="hilstab_ctrl", help="C identifier prefix and file stem")
    d.add_argument("--out-dir", metavar="DIR", help="write PREFIX.h, PREFIX.c, PREFIX.json, PREFIX.mat here")
    add_json_flag(d)
    d.set_defaults(func=cmd_discretize)


def _units(text: str) -> dict[str, str]:
    try:
        value = json.loads(text)
    except json.JSONDecodeError:
        raise argparse.ArgumentTypeError('--units takes JSON such as {"length": "mm"}') from None
    if not isinstance(value, dict) or not all(isinstance(v, str) for v in value.values()):
        raise argparse.ArgumentTypeError('--units takes a JSON object of strings such as {"length": "mm"}')
    return value


def _write(path: str | None, content: bytes) -> None:
    if path is None or path == "-":
        sys.stdout.buffer.write(content)
        sys.stdout.flush()
        return
    try:
        Path(path).write_bytes(content)
    except OSError as exc:
        raise CliError(f"{path}: {exc.strerror}") from None


def cmd_export(args: argparse.Namespace) -> int:
    if args.format in MODEL_FORMATS:
        sys_ = load_model_file(args.file)
        raw = read_json(args.file)
        name = args.name or (raw.get("name") if isinstance(raw.get("name"), str) else Path(args.file).stem)
        desc = raw.get("description") if isinstance(raw.get("description"), str) else ""
        content, _, _ = export_model(sys_, args.format, name, desc)
    else:
        sets = load_measurement_file(args.file, args.units, args)
        content, _, _ = export_measurement(sets, args.format)
    _write(args.output, content)
    return EXIT_OK


def _controller_dict(path: str) -> dict[str, Any]:
    data = read_json(path)
    if not isinstance(data, Mapping):
        raise CliError(f"{path}: a controller file holds a JSON object")
    inner = data.get("controller")
    body = dict(inner) if isinstance(inner, Mapping) else dict(data)
    for key in ("inputs", "outputs"):
        if key not in body and key in data:
            body[key] = data[key]
    return {k: v for k, v in body.items() if k in ("K", "A", "B", "C", "D", "inputs", "outputs") and v is not None}


def _human(r: Mapping[str, Any]) -> str:
    c = r["controller"]
    lines = [f"{r['method']} at T = {r['sample_time_s']:g} s: {len(c['A'])} states, inputs {c['inputs']}, "
             f"outputs {c['outputs']}; controller {'stable' if r['controller_stable'] else 'UNSTABLE'}"]
    if r["poles"]:
        lines.append(table(["real", "imag", "abs", "omega_n_rad_s", "zeta"],
                           [[p["real"], p["imag"], p["abs"], p["omega_n_rad_s"], p["zeta"]] for p in r["poles"]]))
    cl = r["closed_loop"]
    if cl is not None:
        lines.append(f"sampled loop ({cl['delay_samples']} sample delay): "
                     f"{'stable' if cl['stable'] else 'UNSTABLE'}, largest |z| {cl['spectral_radius']:.6g}")
        if cl["b_max"] is not None:
            cont = cl["b_max_continuous"]
            lines.append(f"b_max {cl['b_max']:.6g} {cl['b_max_unit']} at {cl['chatter_frequency_rad_s']:.6g} rad/s"
                         + (f" (continuous {cont:.6g}, change {100 * cl['b_max_relative_change']:+.3g} %)"
                            if cont else ""))
        if cl["note"]:
            lines.append(f"note: {cl['note']}")
    for f in r.get("files", []):
        lines.append(f"wrote {f}")
    return "\n".join(lines)


def cmd_discretize(args: argparse.Namespace) -> int:
    model = load_model_file(args.model) if args.model else None
    from app.engine.io.matfile import savemat_bytes
    from app.engine.synthesis.discrete import discretization_report  # imports cvxpy

    report, dc = discretization_report(
        _controller_dict(args.controller), args.sample_time, args.method, args.prewarp, model,
        args.cutting_output, args.cutting_input, args.delay_samples, args.prefix,
    )
    if args.out_dir:
        out = Path(args.out_dir)
        try:
            out.mkdir(parents=True, exist_ok=True)
            code = report["code"]
            files = {code["header_name"]: code["header"].encode(), code["source_name"]: code["source"].encode(),
                     f"{args.prefix}.json": (json.dumps(report["controller"], indent=1) + "\n").encode(),
                     f"{args.prefix}.mat": savemat_bytes(dc.mat_variables())}
            for fname, content in files.items():
                (out / fname).write_bytes(content)
        except OSError as exc:
            raise CliError(f"{args.out_dir}: {exc.strerror}") from None
        report = {**report, "files": [str(out / f) for f in files]}
    emit(report, args.json, _human)
    return EXIT_OK
