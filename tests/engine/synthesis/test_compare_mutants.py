"""Mutation-driven tests of app.engine.synthesis.compare (docs/testing.md).

On eq. (5.20) with the state measured: the table's figures against independent
computations (H2 by the Lyapunov equation, H-infinity by SLICOT's ab13dd through
python-control, b_max by a dense frequency scan), and the optimal-damping PD gain
against the damping of the tool mode evaluated here around it (a local and a coarse
global scan).
"""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any

import control
import numpy as np
import scipy.linalg

from app.engine.core import modes
from app.engine.core.statespace import StateSpace
from app.engine.synthesis import compare
from app.engine.synthesis.design import cutting_metrics, open_loop_mode_names
from app.engine.synthesis.plant import from_model, plant_from_arrays
from app.engine.synthesis.verify import Controller
from tests.engine.synthesis.synthesis_cases import published_model

ROW_KEYS = {"design", "b_max", "tool_mode_zeta", "tool_mode_frequency_rad_s", "peak_control_per_cutting_force",
            "hinf", "h2"}


def _plant() -> Any:
    return from_model(published_model("eq_5_20_identified"))


def _gain(plant: Any, dkd: float) -> np.ndarray:
    K = np.zeros((plant.nu, plant.ny))
    K[0, plant.y_names.index("dy_a")] = -dkd
    return K


def _loop(plant: Any, K: np.ndarray, Bw: np.ndarray, Cz: np.ndarray, Dzu: np.ndarray) -> tuple[np.ndarray, ...]:
    """The static loop u = K y (state measured, D21 = D22 = 0) on the channel (Bw, Cz + Dzu u)."""
    A = plant.A + plant.B2 @ K @ plant.C2
    return A, Bw, Cz + Dzu @ K @ plant.C2


def _h2(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> float:
    P = scipy.linalg.solve_continuous_lyapunov(A, -B @ B.T)
    return math.sqrt(float(np.trace(C @ P @ C.T)))


def _hinf(A: np.ndarray, B: np.ndarray, C: np.ndarray) -> float:
    return float(control.linfnorm(control.ss(A, B, C, np.zeros((C.shape[0], B.shape[1]))))[0])


def _bmax_dense(A: np.ndarray, b: np.ndarray, c: np.ndarray) -> float:
    lam = np.linalg.eigvals(A)
    w = np.unique(np.concatenate([np.geomspace(1.0, 1e5, 20001),
                                  *[abs(p.imag) * (1 + np.linspace(-0.2, 0.2, 4001)) for p in lam if p.imag > 0]]))
    n = A.shape[0]
    re = np.array([(c @ np.linalg.solve(1j * om * np.eye(n) - A, b))[0, 0].real for om in w])
    k = int(np.argmin(re))
    fine = np.linspace(w[max(k - 1, 0)], w[min(k + 1, w.size - 1)], 2001)
    re2 = np.array([(c @ np.linalg.solve(1j * om * np.eye(n) - A, b))[0, 0].real for om in fine])
    return -1.0 / (2.0 * float(np.min(re2)))


def test_row_figures_are_the_closed_loop_norms() -> None:
    plant = _plant()
    K = _gain(plant, 5.0)
    ctrl = Controller.static(K)
    row = compare._row("some design", plant, ctrl, "a note")
    assert row is not None
    assert set(row) == ROW_KEYS | {"note"}
    assert row["design"] == "some design" and row["note"] == "a note"
    A, B, C = _loop(plant, K, plant.B1, plant.C1, plant.D12)
    np.testing.assert_allclose(row["h2"], _h2(A, B, C), rtol=1e-8)
    np.testing.assert_allclose(row["hinf"], _hinf(A, B, C), rtol=1e-6)
    cut = plant.cutting
    Ac, bc, cc = _loop(plant, K, cut.Bw, cut.Cz, cut.Dzu)
    np.testing.assert_allclose(row["b_max"], _bmax_dense(Ac, bc, cc), rtol=1e-6)
    # peak control per cutting force: ||K C2 (sI - A)^-1 Bw||_inf
    np.testing.assert_allclose(row["peak_control_per_cutting_force"], _hinf(Ac, bc, K @ plant.C2), rtol=1e-6)
    cm = cutting_metrics(plant, ctrl)
    assert row["tool_mode_zeta"] == cm["tool_mode_zeta"] and row["tool_mode_frequency_rad_s"] == cm[
        "tool_mode_frequency_rad_s"]
    # the tool mode's figures are those of a closed-loop pole
    lam = np.linalg.eigvals(A)
    pole = lam[np.argmin(np.abs(np.abs(lam) - row["tool_mode_frequency_rad_s"]))]
    np.testing.assert_allclose(-pole.real / abs(pole), row["tool_mode_zeta"], rtol=1e-8)
    # without a note, no note key
    assert set(compare._row("x", plant, ctrl)) == ROW_KEYS


def test_row_of_an_unstable_loop_is_none() -> None:
    plant = _plant()
    # positive velocity feedback at the actuator: negative damping
    K = _gain(plant, -1e3)
    assert np.max(np.linalg.eigvals(plant.A + plant.B2 @ K @ plant.C2).real) > 0
    assert compare._row("x", plant, Controller.static(K)) is None


def _zeta(plant: Any, names: Any, dkd: float) -> float:
    """The tool mode's damping under u = -dkd dy_a, by continuation from the open loop."""
    A = plant.A + plant.B2 @ _gain(plant, dkd) @ plant.C2
    if np.max(np.linalg.eigvals(A).real) >= 0:
        return -1.0
    tool = modes.closed_loop_modes(plant.A, A, names).modes.get(modes.TOOL)
    assert tool is not None and tool.identity == "named"
    return float(tool.zeta)


def test_optimal_damping_pd_maximises_the_tool_mode_damping() -> None:
    plant = _plant()
    out = compare.optimal_damping_pd(plant)
    assert out is not None
    dkd, ctrl = out
    assert isinstance(dkd, float) and dkd > 0
    # the controller is u = -dkd dy_a and nothing else
    np.testing.assert_array_equal(ctrl.Dk, _gain(plant, dkd))
    assert ctrl.order == 0
    names = open_loop_mode_names(plant)
    z0 = _zeta(plant, names, dkd)
    # a local maximum to the search tolerance: no better value nearby
    for f in (1 - 1e-3, 1 + 1e-3, 1 - 1e-2, 1 + 1e-2, 0.5, 2.0):
        assert _zeta(plant, names, dkd * f) <= z0 + 1e-12
    # and the global one over eight decades around it
    for g in np.geomspace(dkd * 1e-4, dkd * 1e4, 41):
        assert _zeta(plant, names, float(g)) <= z0 + 1e-12
    # the damping is well above the plant's own (the retuned PD damps the tool mode)
    assert z0 > 2 * _zeta(plant, names, 0.0)


def _four_state(A: np.ndarray, y_names: list[str], nu: int = 1, cutting: tuple[int, int] | None = (0, 1)) -> Any:
    B1 = np.array([[0.0], [0.0], [0.0], [1.0]])
    B2 = np.zeros((4, nu))
    B2[2, :] = 1.0
    return plant_from_arrays(A, B1, B2, np.eye(4), np.eye(4), y_names=y_names, cutting=cutting,
                             z_names=y_names, w_names=["w"])


TWO_MASS = np.array([[0, 0, 1, 0], [0, 0, 0, 1], [-2e4, 1e4, -2, 1], [1e4, -1e4, 1, -1]], dtype=float)
Y = ["y_a", "y_t", "dy_a", "dy_t"]


def test_optimal_damping_pd_needs_cutting_velocity_one_control_and_a_tool_mode() -> None:
    assert compare.optimal_damping_pd(_four_state(TWO_MASS, Y)) is not None
    assert compare.optimal_damping_pd(_four_state(TWO_MASS, Y, cutting=None)) is None
    assert compare.optimal_damping_pd(_four_state(TWO_MASS, ["y_a", "y_t", "v_a", "dy_t"])) is None
    assert compare.optimal_damping_pd(_four_state(TWO_MASS, Y, nu=2)) is None
    # real poles only: no tool mode
    assert compare.optimal_damping_pd(_four_state(np.diag([-1.0, -2.0, -3.0, -4.0]), Y)) is None


def test_optimal_damping_pd_on_the_velocity_output_wherever_it_is() -> None:
    # dy_a as the first measurement (states reordered): the gain acts on that column
    P = np.eye(4)[[2, 0, 1, 3]]            # x_new = P x
    A = P @ TWO_MASS @ P.T
    B1 = P @ np.array([[0.0], [0.0], [0.0], [1.0]])
    B2 = P @ np.array([[0.0], [0.0], [1.0], [0.0]])
    names = [Y[i] for i in (2, 0, 1, 3)]
    plant = plant_from_arrays(A, B1, B2, np.eye(4), np.eye(4), y_names=names, z_names=names, cutting=(0, 2))
    ref = compare.optimal_damping_pd(_four_state(TWO_MASS, Y))
    out = compare.optimal_damping_pd(plant)
    assert out is not None and ref is not None
    np.testing.assert_allclose(out[0], ref[0], rtol=1e-4)
    assert out[1].Dk[0, 0] == -out[0] and np.count_nonzero(out[1].Dk) == 1


def _result(metrics: dict[str, Any], method: str = "hinf") -> Any:
    return SimpleNamespace(method=method, metrics=metrics, to_dict=lambda: {"method": method, "x": 1})


def test_comparison_rows() -> None:
    plant = _plant()
    metrics = {"b_max": 1.5, "tool_mode_zeta": 0.2, "tool_mode_frequency_rad_s": 300.0,
               "peak_control_per_cutting_force": 0.9, "hinf": 2.0, "h2": 3.0, "other": 7}
    rows = compare.comparison(plant, _result(metrics, "bmax"))
    assert [r["design"] for r in rows] == ["base PD", "optimal-damping PD", "bmax"]
    base, pd, own = rows
    zero = Controller.static(np.zeros((1, 4)))
    assert base == compare._row("base PD", plant, zero,
                                "the model with u = 0 (the published models are under PD control)")
    dkd, c = compare.optimal_damping_pd(plant)  # type: ignore[misc]
    assert pd["dK_D"] == dkd
    assert pd["note"] == f"u = -dK_D dy_a, dK_D = {dkd:.6g} maximises the tool-mode damping"
    want = compare._row("optimal-damping PD", plant, c, pd["note"])
    assert want is not None
    assert {k: v for k, v in pd.items() if k != "dK_D"} == want
    assert own == {"design": "bmax", **{k: v for k, v in metrics.items() if k != "other"}}
    # the base loop's H2 norm is the open loop's (u = 0)
    np.testing.assert_allclose(base["h2"], _h2(plant.A, plant.B1, plant.C1), rtol=1e-8)
    # the retuned PD damps the tool mode more than the base loop
    assert pd["tool_mode_zeta"] > base["tool_mode_zeta"]


def test_comparison_without_cutting_channel_is_empty() -> None:
    assert compare.comparison(_four_state(TWO_MASS, Y, cutting=None), _result({})) == []


def test_comparison_without_pd_baseline_and_missing_metrics() -> None:
    plant = _four_state(np.diag([-1.0, -2.0, -3.0, -4.0]), Y)
    rows = compare.comparison(plant, _result({"hinf": 1.0}))
    assert [r["design"] for r in rows] == ["base PD", "hinf"]
    assert rows[1] == {"design": "hinf", "b_max": None, "tool_mode_zeta": None, "tool_mode_frequency_rad_s": None,
                       "peak_control_per_cutting_force": None, "hinf": 1.0, "h2": None}


def test_comparison_omits_an_unstable_base_loop() -> None:
    A = TWO_MASS.copy()
    A[2, 2] = +2.0  # negative damping at the actuator: the model with u = 0 is unstable
    plant = _four_state(A, Y)
    rows = compare.comparison(plant, _result({"hinf": 1.0}))
    # the velocity feedback of the retuned PD stabilises it: that row stays (this raised
    # UnstableModelError from the base loop's b_max before the fix in compare.py)
    assert [r["design"] for r in rows] == ["optimal-damping PD", "hinf"]
    K = _gain(plant, rows[0]["dK_D"])
    assert np.max(np.linalg.eigvals(plant.A + plant.B2 @ K @ plant.C2).real) < 0


def test_report_adds_the_comparison_with_nullable_figures() -> None:
    plant = _plant()
    out = compare.report(plant, _result({"b_max": float("inf"), "h2": float("nan"), "hinf": 2.0}))
    assert out["method"] == "hinf" and out["x"] == 1
    own = out["comparison"][-1]
    assert own["design"] == "hinf" and own["b_max"] is None and own["h2"] is None and own["hinf"] == 2.0
    assert [r["design"] for r in out["comparison"]] == ["base PD", "optimal-damping PD", "hinf"]
    assert all(isinstance(v, (str, float, int, type(None))) for r in out["comparison"] for v in r.values())
    assert compare.report(_four_state(TWO_MASS, Y, cutting=None), _result({}))["comparison"] == []


def test_pd_output_name() -> None:
    assert compare.PD_VELOCITY_OUTPUT == "dy_a"
    # a model with the velocity output under another name gets no PD baseline
    sys_ = published_model("eq_5_20_identified")
    renamed = StateSpace.from_arrays(sys_.A, sys_.B, sys_.C, sys_.D, inputs=["u", "w"],
                                     outputs=["y_a", "y_t", "va", "dy_t"])
    assert compare.optimal_damping_pd(from_model(renamed)) is None
