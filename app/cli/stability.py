"""Stability verbs: ``hilstab bmax``, ``hilstab lobes``, ``hilstab root-locus`` and the rig
verbs ``hilstab rig root-locus`` and ``hilstab rig pd-optimum`` (added to the ``rig`` group
of :mod:`app.cli.rig`).

With ``--json`` each prints the API's answer without the ``analysis`` metadata:
``lobes`` that of ``POST /api/v1/models/{id}/stability``, ``root-locus`` that of
``/models/{id}/root-locus``, ``rig root-locus`` and ``rig pd-optimum`` those of
``/rigs/{id}/root-locus`` and ``/rigs/{id}/pd-optimum``; ``bmax`` prints the b_max part.
They call the same engine functions as the API (:mod:`app.engine.stability.analysis`),
which validate the parameters and name the one at fault.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from app.cli import figures
from app.cli.common import (
    EXIT_OK,
    CliError,
    add_json_flag,
    add_rig_source,
    emit,
    load_model_file,
    load_rig_description,
    table,
)
from app.engine.structure.rig import build_rig

if TYPE_CHECKING:  # the stability engine (scipy.optimize) is imported by the verbs that use it
    from app.engine.structure.rig import RigModel


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    b = subparsers.add_parser(
        "bmax", help="stability-lobe limit b_max = -1/(2 min Re G) of a channel",
        description="The exact minimum of Re G(j omega) of one channel of MODEL.json, the chatter frequency and "
        "b_max in the model's force per length (section 5.3); with --cutting-coefficient the depth limit.")
    b.add_argument("model", metavar="MODEL.json", help="model file ('-' for stdin)")
    _channel_args(b)
    b.add_argument("--cutting-coefficient", type=float, metavar="N_PER_MM2", help="K_f in N/mm^2")
    add_json_flag(b)
    b.set_defaults(func=cmd_bmax)

    lo = subparsers.add_parser(
        "lobes", help="turning (and zero-order milling) stability lobes",
        description="b_max, turning lobes with their envelope and, with --milling-teeth, zero-order milling lobes "
        "(Altintas and Budak 1995) of MODEL.json.")
    lo.add_argument("model", metavar="MODEL.json", help="model file ('-' for stdin)")
    _channel_args(lo)
    lo.add_argument("--cutting-coefficient", type=float, metavar="N_PER_MM2", help="K_f in N/mm^2")
    lo.add_argument("--teeth", type=int, help="teeth per revolution of the lobe speeds (1 in turning)")
    lo.add_argument("--lobes", type=int, help="number of lobes k = 0.. (default: all in the speed range)")
    lo.add_argument("--speed-min", type=float, help="lowest spindle speed, rev/min")
    lo.add_argument("--speed-max", type=float, help="highest spindle speed, rev/min")
    lo.add_argument("--points", type=int, default=500, help="speeds of the envelope (default 500)")
    lo.add_argument("--milling-teeth", type=int, help="milling: number of teeth (enables the milling lobes)")
    lo.add_argument("--kt", type=float, metavar="N_PER_MM2", help="milling: K_t in N/mm^2")
    lo.add_argument("--kr", type=float, default=0.3, help="milling: K_n / K_t (default 0.3)")
    lo.add_argument("--immersion", type=float, default=1.0, help="milling: a_e / D (default 1, slotting)")
    lo.add_argument("--mode", choices=["up", "down"], default="down", help="milling: up or down (default)")
    lo.add_argument("--y-channel", metavar="OUTPUT,INPUT", help="milling: normal-direction channel")
    add_json_flag(lo)
    figures.add_plot_flag(lo)
    lo.set_defaults(func=cmd_lobes)

    r = subparsers.add_parser(
        "root-locus", help="root locus of a static loop u = -k y",
        description="Closed-loop poles of MODEL.json with u = -k y on one channel, branches tracked over k, "
        "open-loop poles and the zeros the branches end on.")
    r.add_argument("model", metavar="MODEL.json", help="model file ('-' for stdin)")
    r.add_argument("--input", required=True, help="loop input u")
    r.add_argument("--output", required=True, help="loop output y")
    r.add_argument("--gain-min", type=float, default=0.0, help="lowest gain k, in the output's unit per input unit "
                   "(default 0)")
    r.add_argument("--gain-max", type=float, default=1.0, help="highest gain k (default 1)")
    r.add_argument("--points", type=int, default=200,
                   help="linearly spaced gains; refinement inserts more where poles move fast (default 200)")
    r.add_argument("--radius", type=float, help="only branches within this distance of the origin, rad/s")
    add_json_flag(r)
    figures.add_plot_flag(r)
    r.set_defaults(func=cmd_root_locus)


def register_rig_verbs(verbs: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """``rig root-locus`` and ``rig pd-optimum`` (called by :func:`app.cli.rig.register`)."""
    rl = verbs.add_parser(
        "root-locus", help="root locus over the PD derivative gain K_D (Fig. 5.8)",
        description="Closed-loop poles of the rig over K_D of actuator 1 (eqs. 5.7-5.9), the tool bending and "
        "pitching branches labelled, open-loop poles and zeros.")
    add_rig_source(rl)
    rl.add_argument("--kd-min", type=float, default=0.0, help="N s/m (default 0)")
    rl.add_argument("--kd-max", type=float, help="N s/m (default 5 x the base K_D)")
    rl.add_argument("--points", type=int, default=200,
                    help="linearly spaced K_D values; refinement inserts more (default 200)")
    rl.add_argument("--radius", type=float, default=5000.0, help="branches within this radius, rad/s (5000)")
    add_json_flag(rl)
    figures.add_plot_flag(rl)
    rl.set_defaults(func=cmd_rig_root_locus)

    pd = verbs.add_parser(
        "pd-optimum", help="K_D of maximal tool-mode damping, b_max there and at the base design",
        description="Optimal-damping K_D (bounded optimisation on the tracked tool branch), b_max at it and at "
        "the base K_D, the K_D maximising b_max, and the curves over K_D (section 5.3).")
    add_rig_source(pd)
    pd.add_argument("--kd-min", type=float, help="N s/m (default 2 %% of the base K_D)")
    pd.add_argument("--kd-max", type=float, help="N s/m (default 5 x the base K_D)")
    pd.add_argument("--points", type=int, default=41, help="K_D grid of the curves (default 41)")
    _channel_args(pd)
    add_json_flag(pd)
    pd.set_defaults(func=cmd_rig_pd_optimum)


def _channel_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--output", default="y_t", help="output (default y_t)")
    p.add_argument("--input", default="w", help="input (default w)")


def _rig(args: argparse.Namespace) -> RigModel:
    return build_rig(load_rig_description(args))


def _channel(text: str | None) -> tuple[str, str] | None:
    if text is None:
        return None
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 2 or not all(parts):
        raise CliError(f"a channel is OUTPUT,INPUT, not {text!r}")
    return parts[0], parts[1]


def cmd_bmax(args: argparse.Namespace) -> int:
    from app.engine.stability.bmax import b_max, cutting_coefficient_to_model_units

    sys_ = load_model_file(args.model)
    kf = (None if args.cutting_coefficient is None
          else cutting_coefficient_to_model_units(args.cutting_coefficient, sys_.units))
    if args.cutting_coefficient is not None and not args.cutting_coefficient > 0:
        raise CliError("--cutting-coefficient must be > 0")
    result = {**b_max(sys_, args.output, args.input, kf).to_dict(),
              "cutting_coefficient_N_per_mm2": args.cutting_coefficient}

    def human(r: Mapping[str, Any]) -> str:
        text = (f"b_max = {r['b_max']:.6g} {r['b_max_unit']} at {r['chatter_frequency_rad_s']:.6g} rad/s "
                f"(min Re G = {r['min_real_part']:.6g})")
        if r["depth_limit"] is not None:
            text += f"\ndepth limit = {r['depth_limit']:.6g} {r['depth_limit_unit']}"
        return text

    emit(result, args.json, human)
    return EXIT_OK


def cmd_lobes(args: argparse.Namespace) -> int:
    from app.engine.stability.analysis import MillingSpec, stability_analysis

    sys_ = load_model_file(args.model)
    speeds = None
    if args.speed_min is not None or args.speed_max is not None:
        if args.speed_min is None or args.speed_max is None:
            raise CliError("give both --speed-min and --speed-max")
        speeds = [args.speed_min, args.speed_max]
    milling = None
    if args.milling_teeth is not None:
        if args.kt is None:
            raise CliError("milling lobes need --kt (N/mm^2)")
        milling = MillingSpec(args.milling_teeth, args.kt, args.kr, args.immersion, args.mode,
                              y_channel=_channel(args.y_channel))
    if args.cutting_coefficient is not None and not args.cutting_coefficient > 0:
        raise CliError("--cutting-coefficient must be > 0")
    result = stability_analysis(sys_, args.output, args.input, args.cutting_coefficient, args.teeth, args.lobes,
                                speeds, args.points, milling)

    def human(r: Mapping[str, Any]) -> str:
        rows = [[lobe["k"], min(lobe["spindle_speed_rpm"]), max(lobe["spindle_speed_rpm"]), min(lobe["b_lim"])]
                for lobe in r["lobes"][:15]]
        head = (f"b_max = {r['b_max']:.6g} {r['b_max_unit']} at {r['chatter_frequency_rad_s']:.6g} rad/s; "
                f"asymptote {r['asymptote']:.6g} {r['b_lim_unit']}\n")
        text = head + table(["lobe", "n_min_rpm", "n_max_rpm", "b_lim_min"], rows)
        if r["milling"] is not None:
            text += (f"\nmilling ({r['milling']['teeth']} teeth): asymptote {r['milling']['asymptote']:.6g} "
                     f"{r['milling']['b_lim_unit']}, {len(r['milling']['lobes'])} lobes")
        return text

    emit(result, args.json, human)
    if args.plot:
        figures.save(figures.lobes(result), args.plot)
    return EXIT_OK


def _locus_human(r: Mapping[str, Any]) -> str:
    rows = []
    for b in r["branches"]:
        rows.append([b["label"] or "", complex(b["real"][0], b["imag"][0]), complex(b["real"][-1], b["imag"][-1])])
    head = (f"{len(r['gains'])} gains ({r['inserted_gains']} inserted), {len(r['branches'])} of "
            f"{r['n_branches_total']} branches shown; direct-eig check {r['direct_check_max_rel_error']:.2g}\n")
    zeros = ", ".join(f"{z['real']:.4g}{z['imag']:+.4g}j" for z in r["zeros"][:12])
    return head + table(["label", "pole at first gain", "pole at last gain"],
                        [[a, f"{p:.6g}", f"{q:.6g}"] for a, p, q in rows[:30]]) + f"\nzeros: {zeros}"


def cmd_root_locus(args: argparse.Namespace) -> int:
    from app.engine.stability.analysis import model_root_locus_analysis

    sys_ = load_model_file(args.model)
    result = model_root_locus_analysis(sys_, args.input, args.output, args.gain_min, args.gain_max, args.points,
                                       args.radius)
    emit(result, args.json, _locus_human)
    if args.plot:
        figures.save(figures.root_locus(result, f"root locus u = -k y ({args.input} from {args.output})"), args.plot)
    return EXIT_OK


def cmd_rig_root_locus(args: argparse.Namespace) -> int:
    from app.engine.stability.analysis import rig_root_locus_analysis

    result = rig_root_locus_analysis(_rig(args), args.kd_min, args.kd_max, args.points, args.radius)
    emit(result, args.json, _locus_human)
    if args.plot:
        figures.save(figures.root_locus(result, "rig root locus over K_D"), args.plot)
    return EXIT_OK


def cmd_rig_pd_optimum(args: argparse.Namespace) -> int:
    from app.engine.stability.analysis import pd_optimum_analysis

    result = pd_optimum_analysis(_rig(args), args.kd_min, args.kd_max, args.points, args.output, args.input)

    def human(r: Mapping[str, Any]) -> str:
        pub = r["published"]
        rows = [
            ["base", r["kd_base"], r["zeta_base"], r["b_max_base"], pub["b_max_base_N_per_mm"]],
            ["optimal damping", r["kd_opt"], r["zeta_opt"], r["b_max_at_opt"], pub["b_max_opt_N_per_mm"]],
            ["maximal b_max", r["kd_for_max_b_max"], "", r["b_max_max"], ""],
        ]
        return (table(["design", "K_D_Ns_per_m", "tool_zeta", f"b_max_{r['b_max_unit']}", "published_N_per_mm"],
                      rows)
                + f"\nratio b_max(opt)/b_max(base) = {r['ratio_opt_to_base']:.4g} (published 339/180 = "
                f"{pub['ratio']:.4g}); damping maximum interior: {r['interior_damping_maximum']}")

    emit(result, args.json, human)
    return EXIT_OK
