"""Rig and reduction verbs: ``hilstab rig build`` and ``hilstab reduce``.

``hilstab rig build (--preset seed-rig | RIG.json) --json`` prints the fields of
``POST /api/v1/rigs/{id}/build`` plus the closed-loop model under ``"model"`` in the shape
of the model POST body, so the output feeds the other verbs
(``hilstab rig build --preset seed-rig --json | jq .model > full.json``).
``hilstab reduce MODEL.json --radius 700 --json`` prints ``{"model", "error_report"}``.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping
from typing import Any

from app.cli.common import (
    EXIT_OK,
    add_json_flag,
    add_rig_source,
    emit,
    load_model_file,
    load_rig_description,
    table,
)
from app.cli.stability import register_rig_verbs
from app.engine.structure.modal import METHODS
from app.engine.structure.modal import reduce as engine_reduce
from app.engine.structure.rig import build_rig


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    rig = subparsers.add_parser("rig", help="FE rig models (beam chain under PD control)",
                                description="Build the closed-loop FE model of a rig description.")
    verbs = rig.add_subparsers(dest="rig_command", metavar="VERB", required=True)
    b = verbs.add_parser(
        "build", help="build a rig's closed-loop model (eq. 5.9)",
        description="Validate a rig description (the POST /api/v1/rigs body, SI units) or a shipped preset, "
        "build the closed loop and print states, natural frequencies, named modes and (with --json) the model.")
    add_rig_source(b)
    b.add_argument("--name", help="name of the model in the output (default: '<rig name> FE')")
    add_json_flag(b)
    b.set_defaults(func=cmd_rig_build)
    register_rig_verbs(verbs)  # rig root-locus, rig pd-optimum
    from app.cli.rig_calibrate import register_calibrate

    register_calibrate(verbs)  # rig calibrate (issue 13)

    r = subparsers.add_parser(
        "reduce", help="reduce a model to the modes inside a frequency radius",
        description="Modal truncation (eq. 5.12), modal truncation with static correction, or balanced "
        "truncation of MODEL.json; optionally in measured-state form (eq. 5.13). Prints the reduced model and "
        "the error of each channel against the full model inside the band.")
    r.add_argument("model", metavar="MODEL.json", help="model file ('-' for stdin)")
    r.add_argument("--radius", type=float, default=700.0, help="keep |lambda| <= radius, rad/s (default 700)")
    r.add_argument("--method", choices=list(METHODS), default="modal",
                   help="modal: modal truncation (eq. 5.12); modal_dc: truncation with the static (DC) correction of the "
                   "dropped modes; balanced: balanced truncation (default modal)")
    r.add_argument("--states-as-outputs", metavar="Y1,Y2,..", help="outputs to become the states, comma-separated")
    r.add_argument("--band", type=float, help="band of the error report, rad/s (default: the radius)")
    r.add_argument("--name", default="reduced", help="name of the model in the output")
    add_json_flag(r)
    r.set_defaults(func=cmd_reduce)


def build_result(args: argparse.Namespace) -> dict[str, Any]:
    desc = load_rig_description(args)
    model = build_rig(desc)
    # the build endpoint's fields; nothing is stored here, so there is no model or rig id
    out: dict[str, Any] = {"model_id": None, "rig_id": None, **model.summary()}
    out["model"] = {"name": args.name or f"{desc.name} FE", **model.model.to_dict()}
    return out


def cmd_rig_build(args: argparse.Namespace) -> int:
    result = build_result(args)

    def human(r: Mapping[str, Any]) -> str:
        rows = [[m["index"], m["omega_n_rad_s"], m["omega_n_rad_s"] / 6.283185307179586, m["zeta"], m["kind"]]
                for m in r["modes"][:10]]
        head = (f"{r['n_states']} states ({r['n_structural_states']} structural + {r['n_controller_states']} "
                "controller)\n")
        return head + table(["mode", "omega_n_rad_s", "f_n_Hz", "zeta", "kind"], rows)

    emit(result, args.json, human)
    return EXIT_OK


def cmd_reduce(args: argparse.Namespace) -> int:
    sys_ = load_model_file(args.model)
    states = [s.strip() for s in args.states_as_outputs.split(",")] if args.states_as_outputs else None
    res = engine_reduce(sys_, args.radius, args.method, states, args.band)
    d = res.to_dict()
    result = {"model": {"name": args.name, **d["model"]}, "error_report": d["error_report"],
              "method": d["method"], "radius_rad_s": d["radius_rad_s"], "full_n_states": d["full_n_states"],
              "kept_eigenvalues": d["kept_eigenvalues"], "modal_condition_number": d["modal_condition_number"]}

    def human(r: Mapping[str, Any]) -> str:
        rows = [[c["output"], c["input"], c["max_relative"], c["rms_relative"]]
                for c in r["error_report"]["channels"]]
        return (f"{r['model']['A'].__len__()} of {r['full_n_states']} states kept ({r['method']}, radius "
                f"{r['radius_rad_s']:g} rad/s)\n" + table(["output", "input", "max_rel_err", "rms_rel_err"], rows))

    emit(result, args.json, human)
    return EXIT_OK
