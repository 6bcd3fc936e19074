"""``hilstab synthesize (MODEL.json | PLANT.json) --method ...``: LMI controller design, verified.

The same engine code and the same answer as ``POST /api/v1/models/{id}/synthesize`` (a
model file: roles and weights as options) and ``POST /api/v1/synthesize`` (a generalised
plant file with A, B1, B2, C1, C2, D11, D12, D21, D22, or ``{"plant": {...}}``), without
storing anything; ``--json`` prints the API's shape with the controller inline.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Mapping
from typing import Any

from app.cli.common import EXIT_OK, MODEL_KEYS, CliError, add_json_flag, emit, read_json, table

#: :data:`app.engine.synthesis.METHODS`, written out: importing the engine's synthesis imports
#: cvxpy (about a second of start-up) and argparse reads ``--method``'s choices whenever the
#: parser is built (its usage line lists them). tests/cli/test_startup.py checks both agree.
METHODS = ("hinf", "h2", "lqr", "mixed", "bmax")

#: Channel-role flags of a model file: (flag, role, several names allowed, help), the API's ``roles``.
_ROLE_FLAGS = (
    ("--control", "control", True, "control input(s) u the controller drives (default u)"),
    ("--disturbance", "disturbance", True, "disturbance input(s) w, e.g. the cutting force (default w)"),
    ("--performance", "performance", True, "performance output(s) z to keep small (default y_t)"),
    ("--measured", "measured", True, "measured output(s) y the controller sees (default all outputs)"),
    ("--cutting-output", "cutting_output", False, "output of the cutting channel for b_max (default the first "
     "performance output)"),
    ("--cutting-input", "cutting_input", False, "input of the cutting channel for b_max (default the first "
     "disturbance)"),
)

_CONSTRAINT_FLAGS = (
    ("--min-damping", "min_damping", "minimum closed-loop damping ratio (0-1)"),
    ("--min-decay-rate", "min_decay_rate", "minimum decay rate, 1/s"),
    ("--max-natural-frequency", "max_natural_frequency_rad_s", "largest pole magnitude, rad/s"),
    ("--max-control-gain", "max_control_gain", "spectral-norm bound on the state-feedback gain"),
    ("--max-control-hinf", "max_control_hinf", "H-infinity bound on w -> u (bmax default: 1)"),
    ("--max-hinf", "max_hinf", "H-infinity bound on T_zw (mixed)"),
)


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    p = subparsers.add_parser(
        "synthesize", help="LMI controller design (hinf, h2, lqr, mixed, bmax), verified",
        description="Design a controller for MODEL.json (roles --control/--disturbance/--performance/--measured, "
        "or --roles JSON; the defaults suit the seed models' u, w and y_t) or for a generalised plant PLANT.json (A, B1, B2, C1, C2, D11, D12, D21, D22), verify it "
        "independently (closed-loop poles, H-infinity by Hamiltonian bisection, H2 by Lyapunov, b_max) and print it "
        "with the comparison against the PD baselines. Exit 2 when the design is refused or fails verification.",
    )
    p.add_argument("file", metavar="MODEL.json|PLANT.json", help="model or generalised plant ('-' for stdin)")
    p.add_argument("--method", required=True, choices=list(METHODS),
                   help="hinf: minimise the H-infinity norm of w -> z; h2: the H2 norm; lqr: LQ state feedback "
                   "(checked against Riccati); mixed: H2 under an H-infinity bound (--max-hinf); bmax: maximise the "
                   "stability-lobe limit b_max of the cutting channel")
    roles = p.add_argument_group("channel roles of a model file (the API's roles; or --roles JSON)")
    for flag, key, several, text in _ROLE_FLAGS:
        roles.add_argument(flag, dest=f"role_{key}", nargs="+" if several else None, metavar="NAME", help=text)
    for flag, key, text in _CONSTRAINT_FLAGS:
        p.add_argument(flag, dest=key, type=float, help=text)
    p.add_argument("--roles", type=_json_object, default=None, metavar="JSON",
                   help='roles as JSON, e.g. \'{"control": "u", "disturbance": ["w"], "performance": ["y_t"]}\'')
    p.add_argument("--weights", type=_json_object, default=None, metavar="JSON",
                   help='weights as JSON, e.g. \'{"performance": {"y_t": 1.0}, "control": 0.001}\'')
    p.add_argument("--solver", choices=["clarabel", "scs"], default="clarabel",
                   help="cvxpy solver of the LMIs: clarabel (interior point, default) or scs (first order)")
    add_json_flag(p)
    p.set_defaults(func=cmd_synthesize)


def _json_object(text: str) -> dict[str, Any]:
    try:
        val = json.loads(text)
    except json.JSONDecodeError as exc:
        raise argparse.ArgumentTypeError(f"not valid JSON ({exc.msg})") from None
    if not isinstance(val, dict):
        raise argparse.ArgumentTypeError("must be a JSON object")
    return val


def synthesize_file(path: str, method: str, constraints: Mapping[str, float], roles: Any = None,
                    weights: Any = None, solver: str = "clarabel") -> dict[str, Any]:
    """The design report for a model or plant file (the API's answer without controller_id)."""
    from app.engine.core.statespace import StateSpace
    from app.engine.synthesis import from_model, plant_from_dict, synthesize
    from app.engine.synthesis.compare import report

    data = read_json(path)
    if not isinstance(data, Mapping):
        raise CliError(f"{path}: expected a JSON object (a model with A, B, C or a plant with A, B1, B2, C1, C2)")
    if "plant" in data and isinstance(data["plant"], Mapping):
        data = data["plant"]
    if "B1" in data:
        if roles or weights:
            raise CliError("--roles, the role flags and --weights apply to a model file, not to a generalised plant")
        plant = plant_from_dict(data)
    else:
        sys_ = StateSpace.from_dict({k: data[k] for k in MODEL_KEYS if k in data})
        plant = from_model(sys_, roles, weights)
    res = synthesize(plant, method, constraints=dict(constraints), solver=solver)
    return report(plant, res)


def roles_from_args(args: argparse.Namespace) -> dict[str, Any] | None:
    """The roles of ``--roles`` JSON and the role flags together; a role given both ways is refused."""
    roles = dict(args.roles or {})
    for flag, key, _, _ in _ROLE_FLAGS:
        value = getattr(args, f"role_{key}")
        if value is None:
            continue
        if key in roles:
            raise CliError(f"the role {key!r} is given twice: in --roles and as {flag}")
        roles[key] = value
    return roles or None


def cmd_synthesize(args: argparse.Namespace) -> int:
    cons = {key: getattr(args, key) for _, key, _ in _CONSTRAINT_FLAGS if getattr(args, key) is not None}
    result = synthesize_file(args.file, args.method, cons, roles_from_args(args), args.weights, args.solver)

    def human(r: Mapping[str, Any]) -> str:
        lines = [
            f"{r['method']} {r['structure'].replace('_', ' ')}: verified={r['verified']} "
            f"(solver {r['solver']}, status {r['solver_status']})",
            f"optimum {r['optimum']}, certified bound {r['bound']}, achieved {r['achieved']}",
        ]
        c = r["controller"]
        if "K" in c:
            lines.append(f"K (u = K y, y = {c['inputs']}): {c['K']}")
        else:
            lines.append(f"dynamic controller of order {len(c['A'])} (use --json for the matrices)")
        m = r["metrics"]
        lines.append("metrics: " + ", ".join(f"{k}={v:.6g}" if isinstance(v, float) else f"{k}={v}"
                                            for k, v in m.items() if not isinstance(v, dict | list)))
        # the named closed-loop modes (docs/modes.md): name, frequency, damping, identity
        if m.get("modes"):
            lines.append("modes: " + "; ".join(
                f"{x['name']} {x['omega_n_rad_s']:.6g} rad/s zeta {x['zeta']:.4g} ({x['identity']}, {x['rule']})"
                for x in m["modes"]))
        if m.get("limiting_mode"):
            lim = m["limiting_mode"]
            lines.append(f"limiting mode (nearest the chatter frequency): {lim['name']} at {lim['omega_n_rad_s']:.6g} rad/s")
        if r.get("comparison"):
            keys = ["design", "b_max", "tool_mode_zeta", "peak_control_per_cutting_force", "hinf", "h2"]
            lines.append(table(keys, [[row.get(k) for k in keys] for row in r["comparison"]]))
        return "\n".join(lines)

    emit(result, args.json, human)
    return EXIT_OK
