"""Mutation tests of the LMI-solving parts of synthesis/design.py (docs/testing.md).

Small plants (one or two modes), each design checked against an independent computation:
the Riccati solution by scipy, the closed loop's norms by a dense frequency scan or a
Lyapunov equation solved here, b_max by a dense scan of Re G, the pole regions by numpy
eigenvalues, and the closed-form optimum of a scalar plant.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np
import pytest
import scipy.linalg
import scipy.optimize

from app.engine.core.errors import InfeasibleError, InvalidParameterError, NotConvergedError
from app.engine.stability.bmax import force_per_length_unit
from app.engine.synthesis import design as d
from app.engine.synthesis import plant_from_arrays
from app.engine.synthesis.design import Check, Constraints, SynthesisResult, synthesize
from app.engine.synthesis.verify import Controller

W = np.concatenate([[0.0], np.logspace(-3, 3, 20001)])


# --------------------------------------------------------------------------- helpers (independent)

def _osc(k: float = 4.0, c: float = 0.4, cross: float = 0.3, r: float = 0.5) -> Any:
    """x'' + c x' + k x = u + w; z = [x, cross x', r u] (N = C1^T D12 != 0 when cross != 0
    ... no: D12 sits on its own row), cutting channel w -> x."""
    A = np.array([[0.0, 1.0], [-k, -c]])
    B1 = np.array([[0.0], [1.0]])
    B2 = np.array([[0.0], [1.0]])
    C1 = np.array([[1.0, 0.0], [0.0, cross], [0.0, 0.0]])
    D12 = np.array([[0.0], [0.0], [r]])
    return plant_from_arrays(A, B1, B2, C1, np.eye(2), None, D12, None, cutting=(0, 0))


def _osc_cross() -> Any:
    """z = [x, x' + 0.5 u]: a cross weight N = C1^T D12 != 0."""
    A = np.array([[0.0, 1.0], [-4.0, -0.4]])
    B1 = np.array([[0.0], [1.0]])
    B2 = np.array([[0.0], [1.0]])
    C1 = np.array([[1.0, 0.0], [0.0, 1.0]])
    D12 = np.array([[0.0], [0.5]])
    return plant_from_arrays(A, B1, B2, C1, np.eye(2), None, D12, None, cutting=(0, 0))


def _freq(A: Any, B: Any, C: Any, D: Any, w: Any = W) -> Any:
    """G(j w) for every w, shape (len(w), ny, nu), by the eigen-decomposition of A."""
    lam, V = np.linalg.eig(A)
    CV, WB = C @ V, np.linalg.solve(V, B)
    return np.einsum("ik,wk,kj->wij", CV, 1.0 / (1j * np.asarray(w)[:, None] - lam[None, :]), WB) + D


def _hinf_scan(A: Any, B: Any, C: Any, D: Any) -> float:
    G = _freq(A, B, C, D)
    s = np.array([np.linalg.norm(g, 2) for g in G])
    k = int(np.argmax(s))
    lo, hi = W[max(k - 1, 0)], W[min(k + 1, W.size - 1)]
    f = lambda x: -np.linalg.norm(C @ np.linalg.solve(1j * x * np.eye(A.shape[0]) - A, B) + D, 2)  # noqa: E731
    r = scipy.optimize.minimize_scalar(f, bounds=(lo, hi), method="bounded", options={"xatol": 1e-12})
    return max(float(s.max()), -float(r.fun), float(np.linalg.norm(D, 2)))


def _h2_gram(A: Any, B: Any, C: Any) -> float:
    Wc = scipy.linalg.solve_continuous_lyapunov(A, -B @ B.T)
    return float(np.sqrt(np.trace(C @ Wc @ C.T)))


def _sf_loop(p: Any, K_y: Any) -> tuple[Any, Any, Any, Any]:
    """The closed loop w -> z of u = K_y y, y = C2 x (D21 = D22 = 0)."""
    Kx = K_y @ p.C2
    return p.A + p.B2 @ Kx, p.B1, p.C1 + p.D12 @ Kx, p.D11


def _bmax_scan(A: Any, b: Any, c: Any) -> tuple[float, float]:
    """b_max = -1 / (2 min Re G) and the frequency of the minimum, by a dense scan refined."""
    G = _freq(A, b, c, np.zeros((1, 1)))[:, 0, 0].real
    k = int(np.argmin(G))
    lo, hi = W[max(k - 1, 0)], W[min(k + 1, W.size - 1)]
    f = lambda x: float((c @ np.linalg.solve(1j * x * np.eye(A.shape[0]) - A, b))[0, 0].real)  # noqa: E731
    r = scipy.optimize.minimize_scalar(f, bounds=(lo, hi), method="bounded", options={"xatol": 1e-12})
    m = min(float(G[k]), float(r.fun))
    return -1.0 / (2.0 * m), float(r.x)


def _check(res: Any, name: str) -> Check:
    found = [c for c in res.checks if c.name == name]
    assert len(found) == 1, [c.name for c in res.checks]
    return found[0]


# --------------------------------------------------------------------------- lqr

def test_lqr_against_riccati_and_gramian() -> None:
    p = _osc_cross()
    r = synthesize(p, "lqr")
    A, B, C1, D12 = p.A, p.B2, p.C1, p.D12
    Q, R, N = C1.T @ C1, D12.T @ D12, C1.T @ D12
    P = scipy.linalg.solve_continuous_are(A, B, Q, R, s=N)
    K = -np.linalg.solve(R, B.T @ P + N.T)
    assert np.allclose(r.K, K, rtol=1e-7, atol=1e-9)
    assert np.allclose(r.controller.Dk, K, rtol=1e-7, atol=1e-9) and r.controller.order == 0
    assert np.allclose(r.extra["lqr"]["K_riccati"], K, rtol=1e-9)
    assert np.allclose(r.extra["lqr"]["K_lmi"], K, rtol=1e-6)
    rel = np.linalg.norm(np.array(r.extra["lqr"]["K_lmi"]) - K) / np.linalg.norm(K)
    assert r.extra["lqr"]["relative_difference"] == pytest.approx(rel, rel=1e-3, abs=1e-12)
    assert r.extra["lqr"]["relative_difference"] < 1e-6
    assert r.extra["lqr"]["convention"] == "u = K x"
    # LQ cost: sqrt(trace B1^T P B1) = the closed loop's H2 norm (Gramian)
    cost = float(np.sqrt(np.trace(p.B1.T @ P @ p.B1)))
    Acl, Bcl, Ccl, _ = _sf_loop(p, K)
    assert _h2_gram(Acl, Bcl, Ccl) == pytest.approx(cost, rel=1e-9)
    assert r.achieved == pytest.approx(cost, rel=1e-8)
    assert r.bound == pytest.approx(cost, rel=1e-5) and r.optimum == r.bound
    assert r.metrics["h2"] == pytest.approx(cost, rel=1e-8)
    assert r.metrics["hinf"] == pytest.approx(_hinf_scan(Acl, Bcl, Ccl, p.D11), rel=1e-6)
    poles = np.sort_complex(np.linalg.eigvals(Acl))
    assert np.allclose(np.sort_complex(r.closed_loop_poles), poles, atol=1e-9)
    assert [c.name for c in r.checks] == ["stability", "lqr_gain_agreement", "lq_cost"]
    st = _check(r, "stability")
    assert st.ok and st.bound is None and st.achieved == pytest.approx(float(np.max(poles.real)), abs=1e-9)
    assert st.note == ""
    ag = _check(r, "lqr_gain_agreement")
    assert ag.ok and ag.bound == 1e-6 and ag.achieved == r.extra["lqr"]["relative_difference"] and ag.note == ""
    lq = _check(r, "lq_cost")
    assert lq.ok and lq.bound == r.bound and lq.achieved == r.achieved and lq.note == ""
    assert r.verified and r.reason == "" and r.method == "lqr" and r.structure == "state_feedback"
    assert r.solver == "clarabel" and r.solver_status == "optimal" and r.scaling == "modal"
    assert r.u_names == p.u_names and r.y_names == p.y_names and r.constraints == Constraints()
    t = r.timings_s
    assert set(t) == {"riccati", "lmi", "total"} and 0 < t["riccati"] and 0 < t["lmi"]
    assert t["riccati"] + t["lmi"] <= t["total"] < 30
    # the cutting metrics of the closed loop (w -> x)
    bm, wc = _bmax_scan(Acl, p.cutting.Bw, p.cutting.Cz)
    assert r.metrics["b_max"] == pytest.approx(bm, rel=1e-6)
    assert r.metrics["chatter_frequency_rad_s"] == pytest.approx(wc, rel=1e-3)


def test_lqr_with_scs_and_unscaled_units() -> None:
    # a plant whose states differ by 1e3 in scale: the LMI runs in scaled units, the gain
    # still matches the Riccati gain (the scaling is undone)
    T = np.diag([1e-3, 1.0])
    p0 = _osc_cross()
    A = np.linalg.inv(T) @ p0.A @ T
    p = plant_from_arrays(A, np.linalg.inv(T) @ p0.B1, np.linalg.inv(T) @ p0.B2, p0.C1 @ T,
                          np.eye(2), None, p0.D12, None)
    r = synthesize(p, "lqr")
    Q, R, N = p.C1.T @ p.C1, p.D12.T @ p.D12, p.C1.T @ p.D12
    P = scipy.linalg.solve_continuous_are(p.A, p.B2, Q, R, s=N)
    K = -np.linalg.solve(R, p.B2.T @ P + N.T)
    assert np.allclose(r.K, K, rtol=1e-7)
    assert np.allclose(r.extra["lqr"]["K_lmi"], K, rtol=1e-6)
    assert "b_max" not in r.metrics  # no cutting channel


@pytest.mark.parametrize(("cons", "field"), [
    ({"min_damping": 0.3}, "constraints.min_damping"),
    ({"max_control_gain": 3.0, "min_decay_rate": 0.1}, "constraints.min_decay_rate"),
    ({"max_control_hinf": 3.0}, "constraints.max_control_hinf"),
])
def test_lqr_refuses_constraints(cons: dict[str, float], field: str) -> None:
    with pytest.raises(InvalidParameterError, match="lqr takes no constraints") as e:
        synthesize(_osc_cross(), "lqr", constraints=cons)
    assert e.value.field == field
    assert str(sorted(cons, key=d.CONSTRAINT_NAMES.index)) in str(e.value)


def test_lqr_refusals() -> None:
    p = _osc_cross()
    # output feedback (one measurement)
    po = plant_from_arrays(p.A, p.B1, p.B2, p.C1, np.array([[1.0, 0.0]]), None, p.D12, None)
    with pytest.raises(InvalidParameterError) as e:
        synthesize(po, "lqr")
    assert e.value.field == "roles.measured"
    assert e.value.detail == "lqr needs the state measured (C2 square invertible, D21 = D22 = 0)"
    pd = plant_from_arrays(p.A, p.B1, p.B2, p.C1, np.eye(2), np.array([[0.0], [0.1]]), p.D12, None)
    with pytest.raises(InvalidParameterError) as e:
        synthesize(pd, "lqr")
    assert e.value.field == "plant.D11"
    assert e.value.detail == "lqr needs D11 = 0 (no direct feedthrough from w to z)"
    # no control weight: R = 0
    pr = plant_from_arrays(p.A, p.B1, p.B2, p.C1, np.eye(2), None, np.zeros((2, 1)), None)
    with pytest.raises(InvalidParameterError) as e:
        synthesize(pr, "lqr")
    assert e.value.field == "weights.control"
    assert e.value.detail == "lqr needs D12 of full column rank (a control weight)"
    # two controls, the second with a weight 1e-5 against 1e2 for the first: R = diag(1e4, 1e-10)
    # is singular relative to its largest entry (the rule is relative, 1e-12 of max |R|)
    B2 = np.array([[0.0, 0.0], [1.0, 1.0]])
    D12 = np.array([[0.0, 0.0], [0.0, 0.0], [1e2, 0.0], [0.0, 1e-5]])
    p2 = plant_from_arrays(p.A, p.B1, B2, np.vstack([p.C1, np.zeros((2, 2))]), np.eye(2), None, D12, None)
    with pytest.raises(InvalidParameterError) as e:
        synthesize(p2, "lqr")
    assert e.value.field == "weights.control"


@pytest.mark.parametrize(("sz", "su"), [(1e-4, 1e-4), (1.0, 1e-2), (1e-2, 1.0)])
def test_lqr_weights_far_from_one(sz: float, su: float) -> None:
    # the LQ LMI is normalised by its largest weight: tiny or unbalanced weights still agree
    q = _osc_cross()
    p = plant_from_arrays(q.A, q.B1, q.B2, q.C1 * sz, np.eye(2), None, q.D12 * su, None)
    r = synthesize(p, "lqr")
    Q, R, N = p.C1.T @ p.C1, p.D12.T @ p.D12, p.C1.T @ p.D12
    P = scipy.linalg.solve_continuous_are(p.A, p.B2, Q, R, s=N)
    K = -np.linalg.solve(R, p.B2.T @ P + N.T)
    assert np.allclose(r.K, K, rtol=1e-7)
    K_lmi = np.array(r.extra["lqr"]["K_lmi"])
    assert np.allclose(K_lmi, K, rtol=1e-6)
    rel = float(np.linalg.norm(K_lmi - K) / np.linalg.norm(K))
    assert r.extra["lqr"]["relative_difference"] == pytest.approx(rel, rel=1e-3, abs=1e-15)
    assert r.achieved == pytest.approx(float(np.sqrt(np.trace(p.B1.T @ P @ p.B1))), rel=1e-8)
    assert r.bound == pytest.approx(r.achieved, rel=1e-4)


def test_lqr_riccati_without_a_stabilising_solution() -> None:
    # x' = u + w, z = [0 x; u]: the pole at 0 is unobservable in the cost (Q = 0), on the
    # imaginary axis: no stabilising Riccati solution exists, the design is refused
    p = plant_from_arrays([[0.0]], [[1.0]], [[1.0]], [[0.0], [0.0]], [[1.0]], None, [[0.0], [1.0]], None)
    with pytest.raises((NotConvergedError, d.VerificationError)) as e:
        synthesize(p, "lqr")
    if isinstance(e.value, d.VerificationError):
        assert e.value.field == "method"
        assert e.value.detail.startswith("the lqr design failed verification: stability: unstable closed loop; "
                                         "lqr_gain_agreement: LMI and Riccati gains differ by ")
        assert e.value.detail.endswith(" (relative)")
    else:
        assert e.value.field == "plant"


# --------------------------------------------------------------------------- cutting metrics, mode names

def _two_mode_plant(measure_tool: bool = False) -> Any:
    """Two uncoupled oscillators: x1 (actuator, 3 rad/s) and x2 (tool, 10 rad/s); u drives
    both, the cutting force w only the tool; the tool displacement is the cutting output."""
    w1, z1, w2, z2 = 3.0, 0.05, 10.0, 0.02
    A = np.zeros((4, 4))
    A[0, 2] = A[1, 3] = 1.0
    A[2, 0], A[2, 2] = -w1**2, -2 * z1 * w1
    A[3, 1], A[3, 3] = -w2**2, -2 * z2 * w2
    B1 = np.array([[0.0], [0.0], [0.0], [1.0]])
    B2 = np.array([[0.0], [0.0], [1.0], [0.5]])
    C1 = np.vstack([np.array([[0.0, 1.0, 0.0, 0.0]]), np.zeros((1, 4))])
    D12 = np.array([[0.0], [1.0]])
    ys = ["y_a", "y_t", "dy_a", "dy_t"] if measure_tool else ["y_a", "q", "dy_a", "dq"]
    return plant_from_arrays(A, B1, B2, C1, np.eye(4), None, D12, None, y_names=ys, cutting=(0, 0))


def _zeta_wn(lam: complex) -> tuple[float, float]:
    return -lam.real / abs(lam), abs(lam)


@pytest.mark.parametrize("measure_tool", [False, True])
def test_open_loop_mode_names_by_participation(measure_tool: bool) -> None:
    p = _two_mode_plant(measure_tool)
    ms = d.open_loop_mode_names(p)
    lam = np.linalg.eigvals(p.A)
    up = sorted((x for x in lam if x.imag > 0), key=abs)
    tool, pitch = ms.get("tool"), ms.get("pitching")
    assert tool is not None and pitch is not None
    assert tool.pole == pytest.approx(up[1], abs=1e-9) and pitch.pole == pytest.approx(up[0], abs=1e-9)
    assert tool.zeta == pytest.approx(_zeta_wn(up[1])[0], rel=1e-9) and tool.omega_n_rad_s == pytest.approx(10.0, rel=1e-12)
    assert pitch.zeta == pytest.approx(0.05, rel=1e-9) and pitch.omega_n_rad_s == pytest.approx(3.0, rel=1e-12)
    assert "y_t" in ms.output_names and ms.n_states == 4
    # the tool mode's share at y_t is (nearly) all of it: uncoupled, x2 alone is seen there
    assert tool.participation["y_t"] == pytest.approx(1.0, abs=1e-12)
    assert pitch.participation["y_a"] == pytest.approx(1.0, abs=1e-12)


def test_open_loop_mode_names_without_cutting_or_inputs_of_w() -> None:
    p0 = _two_mode_plant()
    p = plant_from_arrays(p0.A, p0.B1, p0.B2, p0.C1, np.eye(4), None, p0.D12, None, y_names=list(p0.y_names))
    ms = d.open_loop_mode_names(p)
    assert ms.get("tool") is None and "y_t" not in ms.output_names
    assert [m.name for m in ms.modes] == ["mode_1", "mode_2"]
    assert [m.omega_n_rad_s for m in ms.modes] == pytest.approx([3.0, 10.0], rel=1e-12)
    # u alone does not reach the pitching mode; only w's column... B1 and B2 are both used:
    # a plant whose u reaches the tool mode only, w the actuator mode only still names both
    B1 = np.array([[0.0], [0.0], [1.0], [0.0]])
    B2 = np.array([[0.0], [0.0], [0.0], [1.0]])
    for b1, b2 in ((B1, B2), (B2, B1)):
        q = plant_from_arrays(p0.A, b1, b2, p0.C1, np.eye(4), None, p0.D12, None,
                              y_names=list(p0.y_names), cutting=(0, 0))
        ms = d.open_loop_mode_names(q)
        assert ms.get("tool") is not None and ms.get("pitching") is not None
        assert ms.get("tool").omega_n_rad_s == pytest.approx(10.0)


def test_cutting_metrics_against_a_direct_scan() -> None:
    p = _two_mode_plant()
    K = np.array([[-2.0, -1.0, -0.6, -0.3]])  # a hand-picked stabilising gain on the states
    Acl = p.A + p.B2 @ K
    assert np.max(np.linalg.eigvals(Acl).real) < 0
    out = d.cutting_metrics(p, Controller.static(K))
    bm, wc = _bmax_scan(Acl, p.cutting.Bw, p.cutting.Cz)
    assert out["b_max"] == pytest.approx(bm, rel=1e-6)
    assert out["chatter_frequency_rad_s"] == pytest.approx(wc, rel=1e-3)
    assert out["b_max_unit"] == force_per_length_unit(dict(p.units or {})) == "N/m"
    assert "b_max_note" not in out
    # peak control per cutting force: max over w of |K (jw - Acl)^-1 b_w|
    peak = _hinf_scan(Acl, p.cutting.Bw, K, np.zeros((1, 1)))
    assert out["peak_control_per_cutting_force"] == pytest.approx(peak, rel=1e-6)
    # the tool mode's continuation: the closed-loop pole nearest 10 rad/s
    lam = [x for x in np.linalg.eigvals(Acl) if x.imag > 0]
    tool = min(lam, key=lambda x: abs(abs(x) - 10.0))
    assert out["tool_mode_frequency_rad_s"] == pytest.approx(abs(tool), rel=1e-6)
    assert out["tool_mode_zeta"] == pytest.approx(-tool.real / abs(tool), rel=1e-6)
    assert out["limiting_mode"]["distance_rad_s"] == pytest.approx(
        min(abs(abs(x) - wc) for x in lam), rel=1e-3, abs=1e-3)
    # the open-loop names can be given: the same names as the participation rule
    out2 = d.cutting_metrics(p, Controller.static(K), Acl, d.open_loop_mode_names(p))
    assert out2["tool_mode_zeta"] == out["tool_mode_zeta"]
    # other names given: the tool mode is then what they say (none here)
    from app.engine.core import modes
    none = modes.ModeSet((), (), 4)
    out3 = d.cutting_metrics(p, Controller.static(K), Acl, none)
    assert out3["tool_mode_zeta"] is None


def test_cutting_metrics_without_a_stability_limit() -> None:
    # x' = -x + u + w, cutting w -> x: G = 1/(s + 1 - k) has Re G > 0 at every frequency
    p = plant_from_arrays([[-1.0]], [[1.0]], [[1.0]], [[1.0], [0.0]], [[1.0]], None, [[0.0], [1.0]], None,
                          cutting=(0, 0))
    out = d.cutting_metrics(p, Controller.static(np.array([[-0.5]])))
    assert out["b_max"] == float("inf")
    assert out["chatter_frequency_rad_s"] is None
    assert out["b_max_note"] == "no stability limit"
    assert "b_max_unit" not in out
    # peak control per cutting force: |k / (s + 1.5)| at s = 0
    assert out["peak_control_per_cutting_force"] == pytest.approx(0.5 / 1.5, rel=1e-9)
    assert out["limiting_mode"] is None


# --------------------------------------------------------------------------- result types

def test_check_to_dict_values_and_nulls() -> None:
    c = Check("hinf", 2.5, 1.25, True, "a note")
    assert c.to_dict() == {"name": "hinf", "bound": 2.5, "achieved": 1.25, "ok": True, "note": "a note"}
    c = Check("bmax", None, float("inf"), False)
    assert c.to_dict() == {"name": "bmax", "bound": None, "achieved": None, "ok": False, "note": ""}
    assert Check("x", float("nan"), float("nan"), True).to_dict()["bound"] is None


def _result(K: Any, ctrl: Controller, extra: dict[str, Any]) -> SynthesisResult:
    return SynthesisResult(
        method="hinf", structure="output_feedback" if K is None else "state_feedback", controller=ctrl, K=K,
        u_names=("u1",), y_names=("y1", "y2"), optimum=1.5, bound=float("inf"), achieved=1.25, verified=False,
        reason="r: why", solver="scs", solver_status="optimal_x",
        checks=(Check("stability", None, -0.5, True), Check("hinf", 1.6, 1.25, False, "n")),
        closed_loop_poles=np.array([-1.0 + 2.0j, -3.0 + 0.0j]),
        metrics={"hinf": 1.25, "b_max": float("inf"), "b_max_note": "no stability limit", "k": 3},
        constraints=Constraints(min_damping=0.2), scaling="balanced",
        timings_s={"lmi": 0.5, "total": 1.0}, extra=extra,
    )


def test_synthesis_result_dicts() -> None:
    K = np.array([[1.0, -2.0]])
    r = _result(K, Controller.static(K), {"lqr": {"a": 1}, "bmax": {"b": 2}, "other": 3})
    assert r.controller_dict() == {"K": [[1.0, -2.0]], "inputs": ["y1", "y2"], "outputs": ["u1"]}
    t = r.to_dict()
    assert t == {
        "method": "hinf", "structure": "state_feedback",
        "controller": {"K": [[1.0, -2.0]], "inputs": ["y1", "y2"], "outputs": ["u1"]},
        "optimum": 1.5, "bound": None, "achieved": 1.25, "verified": False, "reason": "r: why",
        "solver": "scs", "solver_status": "optimal_x",
        "checks": [{"name": "stability", "bound": None, "achieved": -0.5, "ok": True, "note": ""},
                   {"name": "hinf", "bound": 1.6, "achieved": 1.25, "ok": False, "note": "n"}],
        "closed_loop_poles": [[-1.0, 2.0], [-3.0, 0.0]],
        "metrics": {"hinf": 1.25, "b_max": None, "b_max_note": "no stability limit", "k": 3},
        "constraints": Constraints(min_damping=0.2).to_dict(), "scaling": "balanced",
        "timings_s": {"lmi": 0.5, "total": 1.0}, "lqr": {"a": 1}, "bmax": {"b": 2},
    }
    ctrl = Controller(np.array([[-1.0]]), np.array([[1.0, 2.0]]), np.array([[3.0]]), np.array([[4.0, 5.0]]))
    r = replace(_result(None, ctrl, {}), bound=1.75)
    want = {"A": [[-1.0]], "B": [[1.0, 2.0]], "C": [[3.0]], "D": [[4.0, 5.0]], "inputs": ["y1", "y2"], "outputs": ["u1"]}
    assert r.controller_dict() == want
    t = r.to_dict()
    assert t["bound"] == 1.75
    assert t["controller"] == want and "lqr" not in t and "bmax" not in t and t["structure"] == "output_feedback"
    assert r.timings_s is not t["timings_s"]


def test_sym_is_the_symmetric_part() -> None:
    M = np.array([[1.0, 2.0], [4.0, 3.0]])
    assert np.array_equal(d._sym(M), np.array([[1.0, 3.0], [3.0, 3.0]]))


# --------------------------------------------------------------------------- synthesize: closed forms

def _scalar(a: float = -1.0, b1: float = 2.0, b2: float = 1.0, c: float = 1.0, r: float = 0.5) -> Any:
    """x' = a x + b1 w + b2 u, z = [c x; r u], the state measured."""
    return plant_from_arrays([[a]], [[b1]], [[b2]], [[c], [0.0]], [[1.0]], None, [[0.0], [r]], None)


def _gamma_of_pole(m: float, a: float = -1.0, b1: float = 2.0, b2: float = 1.0, c: float = 1.0, r: float = 0.5) -> float:
    """||T_zw||_inf of u = k x with the closed-loop pole at -m (k = -(a + m) / b2): the
    first-order loop peaks at DC, |b1| sqrt(c^2 + r^2 k^2) / m."""
    k = -(a + m) / b2
    return abs(b1) * float(np.sqrt(c**2 + r**2 * k**2)) / m


#: The optimum over m of the scalar plant: m* = (c^2 + e^2 a^2) / (-e^2 a), e = r / b2.
M_STAR = (1.0 + 0.25) / 0.25
GAMMA_STAR = _gamma_of_pole(M_STAR)  # = 2 sqrt(0.2)


def _loop(p: Any, ctrl: Controller, w_cols: Any = None, z_rows: Any = None, u_out: bool = False) -> tuple[Any, ...]:
    """The closed loop of the plant and a controller, D22 included, by hand:
    u = M (Ck xk + Dk C2 x + Dk D21 w), M = (I - Dk D22)^-1."""
    B1, D11, D21 = p.B1, p.D11, p.D21
    C1, D12 = p.C1, p.D12
    if w_cols is not None:
        B1, D11, D21 = B1[:, w_cols], D11[:, w_cols], D21[:, w_cols]
    if z_rows is not None:
        C1, D11, D12 = C1[z_rows], D11[z_rows], D12[z_rows]
    if u_out:
        C1, D11, D12 = np.zeros((p.nu, p.n)), np.zeros((p.nu, B1.shape[1])), np.eye(p.nu)
    Ak, Bk, Ck, Dk = ctrl.Ak, ctrl.Bk, ctrl.Ck, ctrl.Dk
    M = np.linalg.inv(np.eye(p.nu) - Dk @ p.D22)
    # u = Fx x + Fk xk + Fw w; y = C2 x + D21 w + D22 u
    Fx, Fk, Fw = M @ Dk @ p.C2, M @ Ck, M @ Dk @ D21
    Yx, Yk, Yw = p.C2 + p.D22 @ Fx, p.D22 @ Fk, D21 + p.D22 @ Fw
    A = np.block([[p.A + p.B2 @ Fx, p.B2 @ Fk], [Bk @ Yx, Ak + Bk @ Yk]])
    B = np.vstack([B1 + p.B2 @ Fw, Bk @ Yw])
    C = np.hstack([C1 + D12 @ Fx, D12 @ Fk])
    D = D11 + D12 @ Fw
    return A, B, C, D


def _common(r: Any, method: str) -> None:
    assert r.method == method and r.verified and r.reason == "" and r.solver == "clarabel"
    assert r.solver_status == "optimal" and set(r.timings_s) == {"lmi", "verify", "total"}
    assert 0 < r.timings_s["lmi"] and 0 < r.timings_s["verify"]
    assert r.timings_s["lmi"] + r.timings_s["verify"] <= r.timings_s["total"] < 60
    st = _check(r, "stability")
    assert st.ok and st.bound is None and st.note == ""
    assert st.achieved == pytest.approx(float(np.max(r.closed_loop_poles.real)), abs=1e-12)


def test_hinf_state_feedback_of_a_scalar_plant_closed_form() -> None:
    p = _scalar()
    r = synthesize(p, "hinf")
    _common(r, "hinf")
    assert r.optimum == pytest.approx(GAMMA_STAR, rel=1e-5)
    assert r.bound == pytest.approx(r.optimum * 1.005, rel=1e-7)  # the documented back-off
    A, B, C, D = _loop(p, r.controller)
    hinf = _hinf_scan(A, B, C, D)
    assert r.achieved == pytest.approx(hinf, rel=1e-7)
    assert GAMMA_STAR * (1 - 1e-9) <= r.achieved <= r.bound
    assert r.K == pytest.approx(np.array([[-(-1.0 + M_STAR)]]), rel=2e-3) and r.structure == "state_feedback"
    assert np.array_equal(r.controller.Dk, r.K) and r.controller.order == 0
    assert r.closed_loop_poles == pytest.approx(np.linalg.eigvals(A), abs=1e-9)
    assert [c.name for c in r.checks] == ["stability", "hinf"]
    h = _check(r, "hinf")
    assert h.ok and h.bound == r.bound and h.achieved == r.achieved and h.note == ""
    assert r.metrics["hinf"] == r.achieved and r.metrics["hinf_peak_frequency_rad_s"] == pytest.approx(0.0, abs=1e-6)
    assert r.metrics["h2"] == pytest.approx(_h2_gram(A, B, C), rel=1e-8)
    Au, Bu, Cu, Du = _loop(p, r.controller, u_out=True)
    assert r.metrics["control_hinf"] == pytest.approx(_hinf_scan(Au, Bu, Cu, Du), rel=1e-7)
    assert set(r.metrics) == {"hinf", "hinf_peak_frequency_rad_s", "h2", "control_hinf"}
    assert r.constraints == Constraints() and r.extra == {} and r.scaling == "modal"
    assert r.u_names == p.u_names and r.y_names == p.y_names


def test_hinf_backoff_scale_and_scs() -> None:
    p = _scalar()
    r = synthesize(p, "hinf", backoff=0.1, scale=False)
    assert r.scaling == "none"
    assert r.optimum == pytest.approx(GAMMA_STAR, rel=1e-5)
    assert r.bound == pytest.approx(r.optimum * 1.1, rel=1e-7)
    A, B, C, D = _loop(p, r.controller)
    assert GAMMA_STAR * (1 - 1e-9) <= _hinf_scan(A, B, C, D) <= r.bound
    r = synthesize(p, solver="scs")  # the default method is hinf
    assert r.method == "hinf" and r.solver == "scs" and r.optimum == pytest.approx(GAMMA_STAR, rel=1e-3)


def test_h2_state_feedback_against_the_riccati_optimum() -> None:
    p = _scalar()
    r = synthesize(p, "h2")
    _common(r, "h2")
    P = scipy.linalg.solve_continuous_are(p.A, p.B2, p.C1.T @ p.C1, p.D12.T @ p.D12)
    h2_star = float(np.sqrt(np.trace(p.B1.T @ P @ p.B1)))
    assert r.optimum == pytest.approx(h2_star, rel=1e-5)
    assert r.bound == pytest.approx(r.optimum * 1.005, rel=1e-7)
    A, B, C, _ = _loop(p, r.controller)
    assert r.achieved == pytest.approx(_h2_gram(A, B, C), rel=1e-8)
    assert h2_star * (1 - 1e-9) <= r.achieved <= r.bound
    assert [c.name for c in r.checks] == ["stability", "h2"]
    assert _check(r, "h2").bound == r.bound and _check(r, "h2").achieved == r.achieved


def test_mixed_default_bound_is_a_factor_above_the_hinf_optimum() -> None:
    p = _scalar()
    r = synthesize(p, "mixed")
    _common(r, "mixed")
    assert r.constraints.max_hinf == pytest.approx(1.5 * GAMMA_STAR, rel=1e-5)
    A, B, C, D = _loop(p, r.controller)
    hinf, h2 = _hinf_scan(A, B, C, D), _h2_gram(A, B, C)
    assert hinf <= r.constraints.max_hinf * (1 + 1e-6)
    assert r.achieved == pytest.approx(h2, rel=1e-8) and h2 <= r.bound
    assert r.bound == pytest.approx(r.optimum * 1.005, rel=1e-7)
    P = scipy.linalg.solve_continuous_are(p.A, p.B2, p.C1.T @ p.C1, p.D12.T @ p.D12)
    assert h2 >= float(np.sqrt(np.trace(p.B1.T @ P @ p.B1))) * (1 - 1e-9)
    assert [c.name for c in r.checks] == ["stability", "mixed", "max_hinf"]
    mh = _check(r, "max_hinf")
    assert mh.ok and mh.bound == r.constraints.max_hinf and mh.achieved == pytest.approx(hinf, rel=1e-7)


def test_mixed_given_bound() -> None:
    p = _scalar()
    r = synthesize(p, "mixed", constraints={"max_hinf": 0.95})
    assert r.constraints.max_hinf == 0.95
    A, B, C, D = _loop(p, r.controller)
    assert GAMMA_STAR <= _hinf_scan(A, B, C, D) <= 0.95 * (1 + 1e-6)
    assert r.achieved == pytest.approx(_h2_gram(A, B, C), rel=1e-8)
    assert r.achieved <= r.bound
    with pytest.raises(InfeasibleError, match="max_hinf = 0.85 cannot be met by any state feedback") as e:
        synthesize(p, "mixed", constraints={"max_hinf": 0.85})
    assert e.value.field == "constraints.max_hinf"


@pytest.mark.parametrize(("cons", "m_at"), [
    ({"min_decay_rate": 10.0}, 10.0),
    ({"max_natural_frequency_rad_s": 2.0}, 2.0),
    ({"max_control_gain": 2.0}, 3.0),   # |k| <= 2: the pole at -(1 + 2)
    ({"max_control_hinf": 1.0}, 2.0),   # |k| b1 / m <= 1 with k = 1 - m: m <= 2
])
def test_hinf_constrained_scalar_closed_forms(cons: dict[str, float], m_at: float) -> None:
    p = _scalar()
    r = synthesize(p, "hinf", constraints=cons)
    _common(r, "hinf")
    g = _gamma_of_pole(m_at)
    A, B, C, D = _loop(p, r.controller)
    pole = float(np.linalg.eigvals(A)[0].real)
    hinf = _hinf_scan(A, B, C, D)
    # the constrained optimum is at the boundary; the LMI's (one Lyapunov matrix) is no lower
    assert g * (1 - 1e-5) <= r.optimum <= g * 1.01
    assert g * (1 - 1e-9) <= hinf <= r.bound
    name = next(iter(cons))
    c = _check(r, name)
    assert c.ok and c.bound == cons[name] and c.note == ""
    if name == "min_decay_rate":
        assert pole <= -10.0 and c.achieved == pytest.approx(-pole, rel=1e-12)
    elif name == "max_natural_frequency_rad_s":
        assert abs(pole) <= 2.0 and c.achieved == pytest.approx(abs(pole), rel=1e-12)
    elif name == "max_control_gain":
        assert abs(r.K[0, 0]) <= 2.0 * (1 + 1e-6) and c.achieved == pytest.approx(abs(r.K[0, 0]), rel=1e-12)
    else:
        Au, Bu, Cu, Du = _loop(p, r.controller, u_out=True)
        eff = _hinf_scan(Au, Bu, Cu, Du)
        assert eff <= 1.0 * (1 + 1e-6) and c.achieved == pytest.approx(eff, rel=1e-7)
    assert [x.name for x in r.checks] == ["stability", "hinf", name]


def test_hinf_min_damping_of_an_oscillator() -> None:
    p = _osc_cross()
    r0 = synthesize(p, "hinf")
    lam0 = np.linalg.eigvals(_loop(p, r0.controller)[0])
    assert np.min(-lam0.real / np.abs(lam0)) < 0.8  # the region is active
    r = synthesize(p, "hinf", constraints={"min_damping": 0.9})
    lam = np.linalg.eigvals(_loop(p, r.controller)[0])
    zeta = float(np.min(-lam.real / np.abs(lam)))
    assert zeta >= 0.9
    c = _check(r, "min_damping")
    assert c.ok and c.bound == 0.9 and c.achieved == pytest.approx(zeta, rel=1e-9)
    # the region costs performance: the bound is above the unconstrained optimum
    assert r.optimum > r0.optimum * 1.01
    A, B, C, D = _loop(p, r.controller)
    assert r0.optimum * (1 - 1e-6) <= _hinf_scan(A, B, C, D) <= r.bound


# --------------------------------------------------------------------------- infeasible constraints named

@pytest.mark.parametrize(("method", "cons", "name"), [
    # x' = x + ...: stabilising needs |k| > 1, and then |T_uw(0)| = 2 |k| / (|k| - 1) > 2
    ("hinf", {"max_control_hinf": 1.0, "min_decay_rate": 0.1}, "max_control_hinf"),
    ("h2", {"max_control_gain": 0.5}, "max_control_gain"),
])
def test_a_constraint_that_cannot_be_met_alone_is_named(method: str, cons: dict[str, float], name: str) -> None:
    with pytest.raises(InfeasibleError, match=rf"the constraint {name} = {cons[name]} cannot be met by any state feedback"
                       r" with a common Lyapunov matrix") as e:
        synthesize(_scalar(a=1.0), method, constraints=cons)
    assert e.value.field == f"constraints.{name}"


def test_constraints_feasible_alone_but_not_together() -> None:
    # |k| <= 1 puts the pole at -2 at most; a decay rate of 5 needs |k| >= 4
    with pytest.raises(InfeasibleError, match=r"each constraint is feasible alone, but together "
                       r"\['min_decay_rate', 'max_control_gain'\] are infeasible") as e:
        synthesize(_scalar(), "h2", constraints={"min_decay_rate": 5.0, "max_control_gain": 1.0})
    assert e.value.field == "constraints"


def test_output_feedback_infeasible_constraint_is_named_for_a_controller() -> None:
    # an unstable plant cannot be stabilised with an arbitrarily small control effort
    p = plant_from_arrays([[1.0]], [[2.0, 0.0]], [[1.0]], [[1.0], [0.0]], [[1.0]], None, [[0.0], [0.5]], [[0.0, 0.3]])
    with pytest.raises(InfeasibleError, match="max_control_hinf = 0.01 cannot be met by any controller") as e:
        synthesize(p, "hinf", constraints={"max_control_hinf": 0.01})
    assert e.value.field == "constraints.max_control_hinf"


# --------------------------------------------------------------------------- output feedback

def _of_scalar(d22: float = 0.0) -> Any:
    return plant_from_arrays([[-1.0]], [[2.0, 0.0]], [[1.0]], [[1.0], [0.0]], [[1.0]], None, [[0.0], [0.5]],
                             [[0.0, 0.3]], [[d22]])


@pytest.mark.parametrize("d22", [0.0, 0.4])
def test_hinf_output_feedback_against_python_control(d22: float) -> None:
    import control

    from tests.engine.synthesis.synthesis_cases import to_control

    p = _of_scalar(d22)
    gam = float(control.hinfsyn(to_control(_of_scalar()), 1, 1)[2])
    r = synthesize(p, "hinf")
    _common(r, "hinf")
    assert r.structure == "output_feedback" and r.K is None and r.controller.order == 1
    assert r.optimum == pytest.approx(gam, rel=1e-4)
    A, B, C, D = _loop(p, r.controller)
    assert np.max(np.linalg.eigvals(A).real) < 0
    hinf = _hinf_scan(A, B, C, D)
    assert gam * (1 - 1e-6) <= hinf <= r.bound and r.achieved == pytest.approx(hinf, rel=1e-6)
    assert set(r.controller_dict()) == {"A", "B", "C", "D", "inputs", "outputs"}


def test_h2_output_feedback_against_python_control() -> None:
    import control

    from tests.engine.synthesis.synthesis_cases import to_control

    p = _of_scalar()
    k = control.h2syn(to_control(p), 1, 1)
    A, B, C, D = _loop(p, Controller(k.A, k.B, k.C, k.D))
    h2_star = _h2_gram(A, B, C)
    r = synthesize(p, "h2")
    _common(r, "h2")
    assert r.optimum == pytest.approx(h2_star, rel=1e-4)
    A, B, C, D = _loop(p, r.controller)
    assert np.all(D == 0)
    assert h2_star * (1 - 1e-9) <= _h2_gram(A, B, C) <= r.bound
    assert r.achieved == pytest.approx(_h2_gram(A, B, C), rel=1e-7)


# --------------------------------------------------------------------------- bmax

def test_bmax_state_feedback_verified_by_a_scan() -> None:
    p = _osc_cross()
    r = synthesize(p, "bmax")
    _common(r, "bmax")
    assert r.constraints.max_control_hinf == 1.0 and r.constraints.max_natural_frequency_rad_s == pytest.approx(4.0)
    Acl = p.A + p.B2 @ r.K @ p.C2
    lam = np.linalg.eigvals(Acl)
    assert np.max(np.abs(lam)) <= 4.0 * (1 + 1e-6) and np.max(lam.real) < 0
    bm, wc = _bmax_scan(Acl, p.cutting.Bw, p.cutting.Cz)
    assert r.achieved == pytest.approx(bm, rel=1e-6) and r.metrics["b_max"] == pytest.approx(bm, rel=1e-6)
    assert bm >= r.bound * (1 - 1e-6) and r.optimum >= r.bound
    # better than the open loop's b_max, far
    assert bm > 3 * _bmax_scan(p.A, p.cutting.Bw, p.cutting.Cz)[0]
    Au, Bu, Cu, Du = _loop(p, r.controller, u_out=True)
    eff = _hinf_scan(Au, Bu, Cu, Du)
    assert eff <= 1.0 * (1 + 1e-6) and r.metrics["control_hinf"] == pytest.approx(eff, rel=1e-7)
    b = _check(r, "bmax")
    assert b.ok and b.bound == r.bound and b.achieved == r.achieved and b.note == ""
    assert [c.name for c in r.checks] == ["stability", "max_control_hinf", "max_natural_frequency_rad_s", "bmax"]
    x = r.extra["bmax"]
    assert x["starts"] == 2 and 0 < x["lmi_optimum_b"] <= bm * (1 + 1e-6)
    assert set(x) == {"lmi_optimum_b", "starts", "note"}
    assert x["note"] == "LMI start refined on the true b_max; bound certified with the gain fixed"
    assert set(r.to_dict()["bmax"]) == set(x)


def test_bmax_state_feedback_regions_and_gain_bound() -> None:
    p = _osc_cross()
    r = synthesize(p, "bmax", constraints={"min_damping": 0.5, "min_decay_rate": 0.5, "max_control_gain": 5.0})
    Acl = p.A + p.B2 @ r.K @ p.C2
    lam = np.linalg.eigvals(Acl)
    assert np.min(-lam.real / np.abs(lam)) >= 0.5 and np.max(lam.real) <= -0.5
    assert np.linalg.norm(r.K @ p.C2, 2) <= 5.0 * (1 + 1e-6)
    assert r.constraints.max_control_hinf is None
    bm, _ = _bmax_scan(Acl, p.cutting.Bw, p.cutting.Cz)
    assert bm >= r.bound * (1 - 1e-6) and r.achieved == pytest.approx(bm, rel=1e-6)


def test_bmax_infeasible_control_effort_is_named() -> None:
    # an unstable oscillator (negative damping) needs some control effort per cutting force
    A = np.array([[0.0, 1.0], [-4.0, 0.4]])
    p = plant_from_arrays(A, [[0.0], [1.0]], [[0.0], [1.0]], [[1.0, 0.0], [0.0, 0.0]], np.eye(2), None,
                          [[0.0], [0.5]], None, cutting=(0, 0))
    with pytest.raises(InfeasibleError, match="max_control_hinf = 0.01 cannot be met") as e:
        synthesize(p, "bmax", constraints={"max_control_hinf": 0.01})
    assert e.value.field == "constraints.max_control_hinf"


def test_bmax_output_feedback_verified_by_a_scan() -> None:
    A = np.array([[0.0, 1.0], [-4.0, -0.4]])
    p = plant_from_arrays(A, [[0.0, 0.0], [1.0, 0.0]], [[0.0], [1.0]], [[1.0, 0.0], [0.0, 0.0]], [[1.0, 0.0]], None,
                          [[0.0], [0.5]], [[0.0, 0.1]], cutting=(0, 0))
    r = synthesize(p, "bmax")
    _common(r, "bmax")
    assert r.structure == "output_feedback"
    Ac, Bc, Cc, _ = _loop(p, r.controller, w_cols=[0], z_rows=[0])
    bm, _ = _bmax_scan(Ac, Bc, Cc)
    assert bm >= r.bound * (1 - 1e-6) and r.achieved == pytest.approx(bm, rel=1e-6)
    assert r.bound == pytest.approx(r.optimum, rel=0.02) and r.bound <= r.optimum
    Au, Bu, Cu, Du = _loop(p, r.controller, u_out=True)
    assert _hinf_scan(Au, Bu, Cu, Du) <= 1.0 * (1 + 1e-6)


# --------------------------------------------------------------------------- _verify on hand-made controllers (no solve)

#: u = -4 x on the scalar plant: pole -5, ||T||_inf = 2 sqrt(5) / 5 (at DC), ||T||_2 = sqrt(2),
#: ||T_uw||_inf = 4 * 2 / 5 = 1.6.
K4 = np.array([[-4.0]])
HINF4, H24, EFF4 = 2.0 * np.sqrt(5.0) / 5.0, np.sqrt(2.0), 1.6


def _ver(method: str, cons: Constraints, bound: float, optimum: float, K: Any = K4, p: Any = None,
         lyap_active: bool = False) -> tuple[Any, ...]:
    p = _scalar() if p is None else p
    from app.engine.synthesis.scaling import identity_scaling

    if lyap_active:
        return d._verify(p, Controller.static(K), method, cons, bound, optimum, K, identity_scaling(p), True)
    # the default: the Lyapunov bound not active
    return d._verify(p, Controller.static(K), method, cons, bound, optimum, K, identity_scaling(p))


def test_verify_values_of_a_known_loop() -> None:
    checks, poles, metrics, achieved = _ver("hinf", Constraints(), 1.0, 0.85)
    assert poles == pytest.approx(np.array([-5.0]))
    assert achieved == pytest.approx(HINF4, rel=1e-9)
    assert [c.to_dict() for c in checks] == [
        {"name": "stability", "bound": None, "achieved": -5.0, "ok": True, "note": ""},
        {"name": "hinf", "bound": 1.0, "achieved": pytest.approx(HINF4, rel=1e-9), "ok": True, "note": ""},
    ]
    assert metrics == {"hinf": pytest.approx(HINF4, rel=1e-9), "hinf_peak_frequency_rad_s": 0.0,
                       "h2": pytest.approx(H24, rel=1e-9), "control_hinf": pytest.approx(EFF4, rel=1e-9)}
    checks, _, _, achieved = _ver("h2", Constraints(), 1.5, 1.4)
    assert achieved == pytest.approx(H24, rel=1e-9)
    assert checks[1].name == "h2" and checks[1].ok and checks[1].bound == 1.5


def test_verify_unstable_loop() -> None:
    checks, poles, metrics, achieved = _ver("hinf", Constraints(), 1.0, 0.85, K=np.array([[2.0]]))
    assert poles == pytest.approx(np.array([1.0])) and metrics == {} and np.isnan(achieved)
    assert [c.to_dict() for c in checks] == [
        {"name": "stability", "bound": None, "achieved": 1.0, "ok": False, "note": "closed-loop pole with Re = 1 >= 0"}]
    # exactly on the axis is not stable either
    checks, *_ = _ver("hinf", Constraints(), 1.0, 0.85, K=np.array([[1.0]]))
    assert not checks[0].ok and checks[0].note == "closed-loop pole with Re = 0 >= 0"


def test_verify_bound_exceeded_and_optimum_undercut() -> None:
    # the achieved H-infinity norm above the certified bound (beyond the 1e-6 tolerance)
    checks, *_ = _ver("hinf", Constraints(), HINF4 * (1 - 2e-6), 0.5)
    assert not checks[1].ok
    assert checks[1].note == f"achieved {HINF4:.8g} exceeds the certified bound {HINF4 * (1 - 2e-6):.8g}"
    # within the tolerance it holds
    assert _ver("hinf", Constraints(), HINF4 * (1 - 0.5e-6), 0.5)[0][1].ok
    # an achieved value below the LMI optimum (beyond 1e-3) means the solver's optimum is wrong
    opt = HINF4 / (1 - 2e-3)
    checks, *_ = _ver("hinf", Constraints(), 2.0, opt)
    assert not checks[1].ok
    assert checks[1].note == (f"achieved {HINF4:.8g} below the LMI optimum {opt:.8g}: the solver's optimum is wrong")
    assert _ver("hinf", Constraints(), 2.0, HINF4 / (1 - 0.5e-3))[0][1].ok
    # ... not checked when the optimum is of a restricted problem: constraints, the Lyapunov bound
    for cons in (Constraints(min_decay_rate=1.0), Constraints(max_control_hinf=5.0), Constraints(max_control_gain=10.0),
                 Constraints(min_damping=0.1), Constraints(max_natural_frequency_rad_s=9.0)):
        assert _ver("hinf", cons, 2.0, opt)[0][1].ok, cons
    assert _ver("hinf", Constraints(), 2.0, opt, lyap_active=True)[0][1].ok
    # h2 likewise
    checks, *_ = _ver("h2", Constraints(), 1.0, 1.0)
    assert not checks[1].ok and checks[1].note.startswith("achieved 1.4142136 exceeds")


def test_verify_constraint_checks() -> None:
    cons = Constraints(max_control_hinf=1.0, max_control_gain=3.0, min_decay_rate=6.0, min_damping=0.5,
                       max_natural_frequency_rad_s=4.0)
    checks, *_ = _ver("hinf", cons, 2.0, 0.5)
    got = {c.name: c for c in checks}
    assert [c.name for c in checks] == ["stability", "hinf", "max_control_hinf", "max_control_gain", "min_decay_rate",
                                        "max_natural_frequency_rad_s", "min_damping"]
    e = got["max_control_hinf"]
    assert (not e.ok and e.bound == 1.0 and e.achieved == pytest.approx(EFF4, rel=1e-9)
            and e.note == "control-effort bound exceeded")
    g = got["max_control_gain"]
    assert not g.ok and g.bound == 3.0 and g.achieved == pytest.approx(4.0) and g.note == "gain bound exceeded"
    dr = got["min_decay_rate"]
    assert dr.ok is False and dr.bound == 6.0 and np.isnan(dr.achieved) and dr.note == "min_decay_rate: slowest pole has Re = -5 > -6"
    wn = got["max_natural_frequency_rad_s"]
    assert not wn.ok and wn.bound == 4.0 and np.isnan(wn.achieved) and wn.note.startswith("max_natural_frequency_rad_s: ")
    z = got["min_damping"]  # a real pole has damping 1: holds
    assert z.ok and z.bound == 0.5 and z.achieved == 1.0 and z.note == ""
    # all within the bounds (the tolerance 1e-6 admits equality)
    cons = Constraints(max_control_hinf=EFF4, max_control_gain=4.0, min_decay_rate=5.0, max_natural_frequency_rad_s=5.0)
    checks, *_ = _ver("hinf", cons, 2.0, 0.5)
    assert all(c.ok for c in checks), [c for c in checks if not c.ok]
    got = {c.name: c for c in checks}
    assert got["min_decay_rate"].achieved == pytest.approx(5.0) and got["max_natural_frequency_rad_s"].achieved == pytest.approx(5.0)
    assert got["max_control_gain"].achieved == pytest.approx(4.0)
    # the gain is checked only for a state-feedback gain
    from app.engine.synthesis.scaling import identity_scaling

    p = _scalar()
    checks, *_ = d._verify(p, Controller.static(K4), "hinf", Constraints(max_control_gain=1.0), 2.0, 0.5, None,
                           identity_scaling(p))
    assert "max_control_gain" not in [c.name for c in checks]


def test_verify_mixed_and_bmax_checks() -> None:
    checks, _, metrics, achieved = _ver("mixed", Constraints(max_hinf=0.5), 2.0, 0.5)
    assert achieved == pytest.approx(H24, rel=1e-9)
    mh = checks[-1]
    assert mh.name == "max_hinf" and not mh.ok and mh.bound == 0.5 and mh.note == "H-infinity bound exceeded"
    assert mh.achieved == pytest.approx(HINF4, rel=1e-9)
    checks, *_ = _ver("mixed", Constraints(max_hinf=HINF4), 2.0, 0.5)
    assert checks[-1].ok and checks[-1].note == ""
    # max_hinf is the mixed method's constraint: another method's check list does not carry it
    assert [c.name for c in _ver("h2", Constraints(max_hinf=0.5), 2.0, 0.5)[0]] == ["stability", "h2"]
    # mixed: no optimum check (the H2 optimum with an H-infinity bound is not a lower bound)
    assert _ver("mixed", Constraints(max_hinf=1.0), 2.0, 2.0)[0][1].ok
    # bmax on the oscillator with a hand-made gain, against a scan
    p = _osc_cross()
    K = np.array([[-1.0, -1.5]])
    Acl = p.A + p.B2 @ K
    bm, _ = _bmax_scan(Acl, p.cutting.Bw, p.cutting.Cz)
    checks, _, metrics, achieved = _ver("bmax", Constraints(), bm * (1 - 0.5e-6), 0.0, K=K, p=p)
    assert achieved == pytest.approx(bm, rel=1e-6) and metrics["b_max"] == achieved
    assert [c.name for c in checks] == ["stability", "bmax"] and checks[1].ok and checks[1].note == ""
    checks, *_ = _ver("bmax", Constraints(), bm * (1 + 1e-4), 0.0, K=K, p=p)
    assert not checks[1].ok
    assert checks[1].note == f"achieved b_max {achieved:.8g} below the certified {bm * (1 + 1e-4):.8g}"
    assert "peak_control_per_cutting_force" in metrics and "hinf" in metrics
    # no stability limit: b_max inf holds against any bound
    q = plant_from_arrays([[-1.0]], [[1.0]], [[1.0]], [[1.0], [0.0]], [[1.0]], None, [[0.0], [1.0]], None, cutting=(0, 0))
    checks, _, metrics, achieved = _ver("bmax", Constraints(), 1e6, 0.0, K=np.array([[-0.5]]), p=q)
    assert achieved == float("inf") and checks[-1].ok and metrics["b_max_note"] == "no stability limit"
    # hinf with a cutting channel: the metrics carry b_max, the achieved value stays the H-infinity norm
    checks, _, metrics, achieved = _ver("hinf", Constraints(), 10.0, 0.0, K=K, p=p)
    Acl, B, C, D = _sf_loop(p, K)
    assert achieved == pytest.approx(_hinf_scan(Acl, B, C, D), rel=1e-7) and metrics["b_max"] == pytest.approx(bm, rel=1e-6)
    assert [c.name for c in checks] == ["stability", "hinf"]


def test_name_infeasible_without_constraints_names_the_plant() -> None:
    p = _scalar()
    pr, _ = d._scaled_problem(p, Constraints(), False, True)
    e = d._name_infeasible(pr, "hinf", "clarabel", None)
    assert isinstance(e, InfeasibleError) and e.field == "plant" and e.detail == "the synthesis LMIs are infeasible"
    # mixed without a fixed bound: max_hinf is not among the names
    e = d._name_infeasible(pr, "mixed", "clarabel", None)
    assert e.field == "plant"


def test_scaled_problem_channels_in_original_units() -> None:
    # the normalised channels times their factors are the scaled plant's channels: the
    # H-infinity norm of the main channel (open loop, stable) is main_f times the scaled one's
    p = _osc_cross()
    for scale, kind in ((True, "modal"), (False, "none")):
        pr, S = d._scaled_problem(p, Constraints(min_damping=0.2), False, scale)
        assert S.kind == kind and pr.S is S and pr.cons == Constraints(min_damping=0.2) and pr.output_feedback is False
        w0 = S.omega0
        for ch, f, (B, C, D) in ((pr.main, pr.main_f, (p.B1, p.C1, p.D11)),
                                 (pr.cutting, pr.cutting_f, (p.cutting.Bw, p.cutting.Cz, p.cutting.Dzw)),
                                 (pr.effort, pr.effort_f, (p.B1, np.zeros((1, 2)), np.zeros((1, 1))))):
            As = pr.plant.A
            # the scaled channel at s = j w w0 equals the original at j w, divided by f
            for x in (0.0, 0.7, 3.0):
                g = C @ np.linalg.solve(1j * x * np.eye(2) - p.A, B) + D
                gs = ch.Cz @ np.linalg.solve(1j * x / w0 * np.eye(2) - As, ch.Bw) + ch.Dzw
                assert np.allclose(gs * f, g, rtol=1e-9, atol=1e-12), (ch.name, x)
    # no cutting channel: None and factor 1
    q = _scalar()
    pr, _ = d._scaled_problem(q, Constraints(), True, True)
    assert pr.cutting is None and pr.cutting_f == 1.0 and pr.output_feedback is True
    # D22 != 0: the scaled plant has D22 = 0 (the design is for y - D22 u)
    pr, _ = d._scaled_problem(_of_scalar(0.4), Constraints(), True, True)
    assert np.all(pr.plant.D22 == 0)


def test_cutting_metrics_with_feedthrough_and_units() -> None:
    # a cutting output with a direct term, z_cut = x + 0.05 w, in N and mm: Re G shifted by 0.05
    A = np.array([[0.0, 1.0], [-4.0, -0.4]])
    p = plant_from_arrays(A, [[0.0], [1.0]], [[0.0], [1.0]], [[1.0, 0.0], [0.0, 0.0]], np.eye(2),
                          [[0.05], [0.0]], [[0.0], [0.5]], None, cutting=(0, 0))
    p = replace(p, units={"force": "N", "length": "mm"})
    K = np.array([[-1.0, -0.5]])
    Acl = p.A + p.B2 @ K
    G = _freq(Acl, p.cutting.Bw, p.cutting.Cz, np.array([[0.05]]))[:, 0, 0].real
    assert G.min() < 0
    out = d.cutting_metrics(p, Controller.static(K))
    assert out["b_max"] == pytest.approx(-1.0 / (2.0 * G.min()), rel=1e-6)
    assert out["b_max_unit"] == "N/mm"


def test_mixed_with_constraints_infeasible_together_is_named() -> None:
    # the mixed method's own H-infinity optimum (for its default bound) is already infeasible
    with pytest.raises(InfeasibleError, match=r"each constraint is feasible alone, but together "
                       r"\['min_decay_rate', 'max_control_gain'\] are infeasible") as e:
        synthesize(_scalar(), "mixed", constraints={"min_decay_rate": 5.0, "max_control_gain": 1.0})
    assert e.value.field == "constraints"


def test_verify_peak_at_infinite_frequency() -> None:
    # z1 = x - 3 w: |T(j w)| rises from sqrt(2.6^2 + 0.8^2) at DC to 3 at infinite frequency
    p = plant_from_arrays([[-1.0]], [[2.0]], [[1.0]], [[1.0], [0.0]], [[1.0]], [[-3.0], [0.0]], [[0.0], [0.5]], None)
    checks, _, metrics, achieved = _ver("hinf", Constraints(), 3.5, 0.0, p=p)
    assert achieved == pytest.approx(3.0, rel=1e-7) and metrics["hinf"] == achieved
    assert metrics["hinf_peak_frequency_rad_s"] is None
    assert metrics["h2"] == float("inf")  # a feedthrough: no finite H2 norm
    assert checks[1].ok


def test_verify_gain_norm_and_damping_violation() -> None:
    # two inputs, u = diag(3, 4) x: the spectral norm of the gain is 4 (Frobenius 5)
    A = np.diag([-1.0, -2.0])
    p = plant_from_arrays(A, np.eye(2), np.eye(2), np.vstack([np.eye(2), np.zeros((2, 2))]), np.eye(2), None,
                          np.vstack([np.zeros((2, 2)), np.eye(2)]), None)
    K = -np.diag([3.0, 4.0])
    checks, *_ = _ver("hinf", Constraints(max_control_gain=4.5), 10.0, 0.0, K=K, p=p)
    g = checks[-1]
    assert g.name == "max_control_gain" and g.ok and g.achieved == pytest.approx(4.0, rel=1e-12)
    # a lightly damped loop (zeta 0.1) against a minimum damping of 0.3
    q = _osc_cross()
    K = np.array([[0.0, 0.0]])
    lam = np.linalg.eigvals(q.A)
    zeta = float(np.min(-lam.real / np.abs(lam)))
    checks, *_ = _ver("hinf", Constraints(min_damping=0.3), 100.0, 0.0, K=K, p=q)
    z = [c for c in checks if c.name == "min_damping"]
    assert len(z) == 1 and z[0].ok is False and z[0].bound == 0.3 and np.isnan(z[0].achieved)
    assert z[0].note == f"min_damping: smallest damping ratio {zeta:.6g} < 0.3"


def test_mixed_output_feedback() -> None:
    import control

    from tests.engine.synthesis.synthesis_cases import to_control

    p = _of_scalar()
    gam = float(control.hinfsyn(to_control(p), 1, 1)[2])
    r = synthesize(p, "mixed")
    _common(r, "mixed")
    assert r.structure == "output_feedback"
    # the default bound: 1.5 x the H-infinity optimum (attained here with the H2 feedthrough D_k = 0)
    assert r.constraints.max_hinf == pytest.approx(1.5 * gam, rel=1e-4)
    A, B, C, D = _loop(p, r.controller)
    assert np.all(D == 0)
    assert _hinf_scan(A, B, C, D) <= r.constraints.max_hinf * (1 + 1e-6)
    assert r.achieved == pytest.approx(_h2_gram(A, B, C), rel=1e-7) and r.achieved <= r.bound


def test_mixed_bound_and_region_infeasible_together() -> None:
    # ||T||_inf <= 0.9 alone is feasible (the optimum is 2 sqrt(0.2) = 0.894), a decay rate of 10
    # alone too, but with the pole at -10 or faster ||T||_inf >= 0.922 (the closed form)
    assert GAMMA_STAR < 0.9 < _gamma_of_pole(10.0)
    with pytest.raises(InfeasibleError, match=r"each constraint is feasible alone, but together "
                       r"\['min_decay_rate', 'max_hinf'\] are infeasible") as e:
        synthesize(_scalar(), "mixed", constraints={"max_hinf": 0.9, "min_decay_rate": 10.0})
    assert e.value.field == "constraints"
