"""A design compared with the PD baselines by the numbers that matter at the machine.

Rows (each with ``b_max``, ``tool_mode_zeta``, ``tool_mode_frequency_rad_s``,
``peak_control_per_cutting_force``, ``hinf``, ``h2``):

* ``"base PD"``: the model itself with u = 0. The published 4-state models (eq. 5.14,
  5.20) are models of the rig *under* PD control (section 5.4), so this is the source's
  base-level PD loop;
* ``"optimal-damping PD"``: the PD loop retuned on the model. Extra derivative feedback
  u = -dK_D dy_a at the actuator is what raising the PD's K_D does (without its
  derivative filter, section 5.2); dK_D is chosen to maximise the damping ratio of the
  tool mode (the source's criterion, section 5.3). Needs a measured output ``dy_a``;
  omitted (with a note) otherwise;
* the design itself.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt
import scipy.optimize

from app.engine.core.jsonable import nullable_floats, plain
from app.engine.core.modes import TOOL, closed_loop_modes
from app.engine.synthesis.design import SynthesisResult, cutting_metrics, open_loop_mode_names
from app.engine.synthesis.plant import GeneralizedPlant
from app.engine.synthesis.verify import Controller, closed_loop, eigvals, h2_norm, hinf_norm

FloatArray = npt.NDArray[np.float64]

#: The measured output the optimal-damping PD baseline feeds back.
PD_VELOCITY_OUTPUT = "dy_a"


def _row(design: str, plant: GeneralizedPlant, ctrl: Controller, note: str = "") -> dict[str, Any] | None:
    L = closed_loop(plant, ctrl)
    if not np.all(eigvals(L.A).real < 0):
        return None
    row: dict[str, Any] = {"design": design}
    row.update({k: v for k, v in cutting_metrics(plant, ctrl).items() if k in (
        "b_max", "tool_mode_zeta", "tool_mode_frequency_rad_s", "peak_control_per_cutting_force")})
    row["hinf"] = hinf_norm(L)[0]
    row["h2"] = h2_norm(L)
    if note:
        row["note"] = note
    return row


def optimal_damping_pd(plant: GeneralizedPlant) -> tuple[float, Controller] | None:
    """dK_D >= 0 maximising the tool-mode damping under u = -dK_D dy_a, and its controller."""
    if plant.cutting is None or PD_VELOCITY_OUTPUT not in plant.y_names or plant.nu != 1:
        return None
    iv = plant.y_names.index(PD_VELOCITY_OUTPUT)
    names = open_loop_mode_names(plant)
    # a named open-loop tool mode is needed (with u = 0 the loop is the plant itself); read
    # from the names, not from the base loop's metrics, whose b_max refuses an unstable model
    tool0 = names.get(TOOL)
    if tool0 is None or tool0.identity != "named":
        return None

    def ctrl(dkd: float) -> Controller:
        K = np.zeros((plant.nu, plant.ny))
        K[0, iv] = -dkd
        return Controller.static(K)

    def zeta(dkd: float) -> float:
        A = closed_loop(plant, ctrl(dkd)).A
        lam = eigvals(A)
        if np.max(lam.real) >= 0:
            return -1.0
        # the tool mode is the continuation of the open-loop tool mode (docs/modes.md)
        tool = closed_loop_modes(plant.A, A, names).modes.get(TOOL)
        if tool is None or tool.identity != "named":
            return -1.0 if tool is None else (1.0 if tool.pole.imag == 0 else -1.0)
        return tool.zeta

    # the natural scale of dK_D: the model's damping entries over the control input's size
    b = float(np.max(np.abs(plant.B2))) or 1.0
    scale = float(np.max(np.abs(plant.A @ np.eye(plant.n)[:, [iv]]))) if plant.state_measured() else 1.0
    scale = max(scale / b, 1e-12)
    grid = scale * np.logspace(-4, 4, 161)
    z = np.array([zeta(g) for g in grid])
    k = int(np.argmax(z))
    lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
    res = scipy.optimize.minimize_scalar(lambda x: -zeta(x), bounds=(lo, hi), method="bounded",
                                         options={"xatol": 1e-6 * hi})
    best = float(res.x) if -res.fun >= z[k] else float(grid[k])
    return best, ctrl(best)


def comparison(plant: GeneralizedPlant, result: SynthesisResult) -> list[dict[str, Any]]:
    """The comparison table: base PD, optimal-damping PD (when available), the design."""
    rows: list[dict[str, Any]] = []
    if plant.cutting is None:
        return rows
    zero = Controller.static(np.zeros((plant.nu, plant.ny)))
    base = _row("base PD", plant, zero, "the model with u = 0 (the published models are under PD control)")
    if base is not None:
        rows.append(base)
    pd = optimal_damping_pd(plant)
    if pd is not None:
        dkd, c = pd
        r = _row("optimal-damping PD", plant, c, f"u = -dK_D {PD_VELOCITY_OUTPUT}, dK_D = {dkd:.6g} maximises the tool-mode damping")
        if r is not None:
            r["dK_D"] = dkd
            rows.append(r)
    own: dict[str, Any] = {"design": result.method}
    own.update({k: result.metrics.get(k) for k in (
        "b_max", "tool_mode_zeta", "tool_mode_frequency_rad_s", "peak_control_per_cutting_force", "hinf", "h2")})
    rows.append(own)
    return rows


def report(plant: GeneralizedPlant, result: SynthesisResult) -> dict[str, Any]:
    """The answer of the API and the CLI ``--json``: the result plus the comparison table."""
    out = result.to_dict()
    # the table's figures are nullable as the metrics are (an unbounded b_max or H2 is null)
    out["comparison"] = plain([nullable_floats(row) for row in comparison(plant, result)])
    return out


def published_comparison_markdown(effort_bounds: tuple[float, ...] = (1.0, 1.5)) -> str:
    """The docs table: every method on eq. (5.14) and eq. (5.20) against the PD baselines.

    ``python -m app.engine.synthesis.compare`` prints it (docs/synthesis.md).
    """
    import json
    from importlib import resources

    from app.engine.core.statespace import StateSpace
    from app.engine.synthesis.design import synthesize
    from app.engine.synthesis.plant import from_model

    data = json.loads(resources.files("app.data").joinpath("published_models.json").read_text())
    out = []
    head = ("| model | design | constraints | b_max | tool-mode zeta | tool-mode freq (rad/s) "
            "| peak u/w | ||T_zw||_inf | ||T_zw||_2 |")
    out.append(head)
    out.append("|" + "---|" * 10)
    for key, label, (bu_key, bw_key) in (
        ("eq_5_14_fe_reduced", "5.14", ("B_w_as_printed", "B_u_as_printed")),  # labels swapped, see docs
        ("eq_5_20_identified", "5.20", ("B_u", "B_w")),
    ):
        m = data[key]
        sys = StateSpace.from_arrays(m["A"], np.column_stack([m[bu_key], m[bw_key]]), np.eye(4), None,
                                     ["u", "w"], ["y_a", "y_t", "dy_a", "dy_t"])
        plant = from_model(sys)
        band = 2.0 * float(np.max(np.abs(np.linalg.eigvals(sys.A))))
        rows: list[tuple[str, str, dict[str, Any]]] = []
        first = True
        for method, cons in [("lqr", {}), ("h2", {}), ("hinf", {}), ("mixed", {}), ("bmax", {})] + [
            (meth, {"max_control_hinf": e, "max_natural_frequency_rad_s": band})
            for e in effort_bounds for meth in ("hinf", "bmax")
        ]:
            res = synthesize(plant, method, constraints=cons)
            if first:
                for r in comparison(plant, res)[:-1]:
                    rows.append((r["design"], "", r))
                first = False
            desc = ", ".join(f"{k}={v:g}" for k, v in cons.items()) or "defaults"
            if method == "bmax" and not cons:
                desc = f"defaults (max_control_hinf=1, max_natural_frequency_rad_s={band:.0f})"
            own = {k: res.metrics.get(k) for k in (
                "b_max", "tool_mode_zeta", "tool_mode_frequency_rad_s", "peak_control_per_cutting_force", "hinf", "h2")}
            rows.append((method, desc, own))
        for design, desc, r in rows:
            def f(x: Any, fmt: str = ".4g") -> str:
                return "-" if x is None else format(float(x), fmt)
            out.append(f"| {label} | {design} | {desc} | {f(r.get('b_max'), '.1f')} | {f(r.get('tool_mode_zeta'), '.3f')} "
                       f"| {f(r.get('tool_mode_frequency_rad_s'), '.0f')} | {f(r.get('peak_control_per_cutting_force'), '.3f')} "
                       f"| {f(r.get('hinf'))} | {f(r.get('h2'))} |")
    return "\n".join(out)


if __name__ == "__main__":  # pragma: no cover - docs generator
    print(published_comparison_markdown())
