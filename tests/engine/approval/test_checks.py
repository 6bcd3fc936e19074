"""Each approval check kind passing and failing on generated data whose truth is known."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from app.engine.approval.checks import ControllerSpec, Subject, evaluate, measurement_units
from app.engine.approval.policy import PolicyError, parse_policy
from app.engine.core.fdata import parse_frf_csv
from app.engine.core.statespace import StateSpace
from tests import approval_truth as truth

SUBJECT = {"model": "m.json", "measurement": "s.csv", "measurement_units": {"length": "mm"},
           "controller": "c.json", "baseline": "b.json"}


def model(A: np.ndarray | None = None, units: dict[str, str] | None = None) -> StateSpace:
    return StateSpace.from_dict(truth.model_doc(A, units=units))


def measured(delay_s: float = 0.0, units: dict[str, str] | None = None, scale: float = 1.0, seed: int = 1) -> Any:
    text = "\n".join(truth.measurement_rows(delay_s=delay_s, scale=scale, seed=seed)) + "\n"
    return parse_frf_csv(text, units or truth.UNITS)


def run(checks: list[dict[str, Any]], *, sys: StateSpace | None = None, meas: Any = "default",
        ctrl_gain: float | None = -10.0, baseline: StateSpace | None = None) -> list[dict[str, Any]]:
    policy = parse_policy({"name": "t", "subject": SUBJECT, "check": checks})
    subject = Subject(
        sys if sys is not None else model(), measured() if meas == "default" else meas,
        None if ctrl_gain is None else ControllerSpec.from_dict(truth.controller_doc(ctrl_gain)),
        baseline if baseline is not None else model(),
    )
    return evaluate(policy, subject).to_dict()["checks"]


def one(check: dict[str, Any], **kw: Any) -> dict[str, Any]:
    return run([check], **kw)[0]


# --------------------------------------------------------------------------- stable


def test_stable_passes_and_fails_on_known_poles() -> None:
    ok = one({"kind": "stable"}, ctrl_gain=None)
    A, _ = truth.matrices()
    assert ok["passed"] and ok["value"] == pytest.approx(float(np.max(np.linalg.eigvals(A).real)), rel=1e-9)
    bad = one({"kind": "stable"}, sys=model(truth.unstable_A()), ctrl_gain=None)
    assert not bad["passed"]
    assert bad["value"] == pytest.approx(-truth.tool_pole(A).real, rel=1e-6)  # the mirrored pole
    assert "unstable model poles" in bad["detail"]


def test_stable_with_a_destabilising_controller_fails_on_the_closed_loop() -> None:
    res = one({"kind": "stable"}, ctrl_gain=10.0)
    assert not res["passed"]
    assert res["evidence"]["closed_loop_max_real_part"] == pytest.approx(truth.closed_loop_max_real(10.0), rel=1e-9)
    assert res["evidence"]["model_max_real_part"] < 0


# --------------------------------------------------------------------------- fit


def test_fit_passes_at_the_noise_level_and_fails_with_a_delay() -> None:
    ok = one({"kind": "fit", "max_nrmse": 0.05})
    # 1 % of |G| plus 0.2 % of the peak: the NRMSE of the truth is about that noise
    assert ok["passed"] and 0.005 < ok["value"] < 0.03
    assert "both in mm/N" in ok["detail"]
    bad = one({"kind": "fit", "max_nrmse": 0.05}, meas=measured(delay_s=0.8e-3))
    # |1 - exp(-j w tau)| over the band: the error a 0.8 ms delay alone makes
    w = truth.OMEGA
    assert not bad["passed"] and bad["value"] > 0.1
    assert bad["value"] < float(np.max(np.abs(1 - np.exp(-1j * w * 0.8e-3)))) + 0.05


def test_fit_per_channel_limit_names_the_worst_channel() -> None:
    res = one({"kind": "fit", "per_channel": {"y_t/w": 0.08}}, meas=measured(delay_s=0.8e-3))
    assert not res["passed"]
    ev = res["evidence"]
    assert ev["worst_channel"] in ev["per_channel_nrmse"] and set(ev["per_channel_nrmse"]) == {"y_a/u", "y_a/w", "y_t/u", "y_t/w"}
    assert "y_t/w NRMSE" in res["detail"]


def test_fit_converts_declared_units_and_flags_a_factor_1000() -> None:
    # the same data written in m/N, declared in m: converted, passes
    meas_m = measured(units={"length": "m"}, scale=1e-3)
    ok = one({"kind": "fit", "max_nrmse": 0.05}, meas=meas_m)
    assert ok["passed"], ok["detail"]
    assert "model in mm/N, measurement in m/N" in ok["detail"] and "scaled by 0.001" in ok["detail"]
    # the same numbers declared as mm although they are m: a clear hint, and a failure
    wrong = one({"kind": "fit", "max_nrmse": 0.05}, meas=measured(units={"length": "mm"}, scale=1e-3))
    assert not wrong["passed"] and "1e-3 times the model" in wrong["detail"]


def test_measurement_units_are_never_guessed() -> None:
    with pytest.raises(PolicyError) as err:
        measurement_units(None, None, carries_units=False)
    assert err.value.field == "subject.measurement_units"
    with pytest.raises(PolicyError):
        measurement_units({"length": "mm"}, {"length": "m"}, carries_units=True)
    assert measurement_units(None, {"length": "um"}, carries_units=True)[0]["length"] == "um"


# --------------------------------------------------------------------------- diagnosis


def test_diagnosis_a_delay_fails_unless_allowed() -> None:
    delayed = measured(delay_s=0.8e-3)
    bad, ok = run([{"kind": "diagnosis"}, {"kind": "diagnosis", "allow": ["time_delay"]}], meas=delayed)
    assert not bad["passed"] and bad["value"] == ["time_delay"] and "not allowed: time_delay" in bad["detail"]
    assert ok["passed"] and ok["value"] == ["time_delay"]
    tau = ok["evidence"]["effects"][0]["parameters"]["tau_s"]
    assert tau == pytest.approx(0.8e-3, rel=0.03)


def test_diagnosis_passes_on_noise_only() -> None:
    res = one({"kind": "diagnosis"})
    assert res["passed"] and res["value"] == [] and "residual is noise" in res["detail"]


# --------------------------------------------------------------------------- b_max


def _b_max_direct() -> float:
    """-1 / (2 min Re G_yt,w) on a dense grid around the tool mode, by direct solves."""
    A, B = truth.matrices()
    w = np.linspace(400.0, 700.0, 30001)
    re = [np.real(np.linalg.solve(1j * x * np.eye(4) - A, B[:, 1])[1]) for x in w]
    return -1.0 / (2.0 * min(re))


def test_b_max_passes_and_fails_around_the_true_value() -> None:
    ref = _b_max_direct()
    assert ref == pytest.approx(185.365, rel=1e-3)  # the source's 180 N/mm class value for eq. 5.20
    ok, bad = run([{"kind": "b_max", "min": 180.0}, {"kind": "b_max", "min": 190.0}])
    assert ok["passed"] and not bad["passed"]
    assert ok["value"] == pytest.approx(ref, rel=1e-6) and ok["unit"] == "N/mm"


def test_b_max_of_an_unstable_model_fails_with_the_reason() -> None:
    res = one({"kind": "b_max", "min": 1.0}, sys=model(truth.unstable_A()), ctrl_gain=None)
    assert not res["passed"] and res["value"] is None and "stable" in res["detail"]


# --------------------------------------------------------------------------- damping


def test_damping_of_the_tool_mode() -> None:
    A, _ = truth.matrices()
    p = truth.tool_pole(A)
    zeta = -p.real / abs(p)
    ok, bad, by_freq = run([{"kind": "damping", "mode": "tool", "min_zeta": 0.01},
                            {"kind": "damping", "mode": "tool", "min_zeta": 0.02},
                            {"kind": "damping", "omega_rad_s": 546.0, "tolerance": 0.02, "min_zeta": 0.01}])
    assert ok["passed"] and ok["value"] == pytest.approx(zeta, rel=1e-9)
    assert not bad["passed"]
    assert by_freq["passed"] and by_freq["evidence"]["omega_n_rad_s"] == pytest.approx(abs(p), rel=1e-9)


def test_damping_by_frequency_with_no_mode_near_fails() -> None:
    res = one({"kind": "damping", "omega_rad_s": 1000.0, "tolerance": 0.05, "min_zeta": 0.01})
    assert not res["passed"] and "no mode within" in res["detail"]


def test_a_rig_build_names_its_tool_mode_by_meta() -> None:
    # meta.tool_mode_index = 1 names the lower (pitching-like, 201 rad/s) mode here
    policy = parse_policy({"name": "t", "subject": {"model": "m"}, "check": [{"kind": "damping", "mode": "tool", "min_zeta": 0.1}]})
    out = evaluate(policy, Subject(model(), model_meta={"tool_mode_index": 1})).to_dict()["checks"][0]
    A, _ = truth.matrices()
    low = min((q for q in np.linalg.eigvals(A) if q.imag > 0), key=abs)
    assert out["value"] == pytest.approx(-low.real / abs(low), rel=1e-9) and "meta.tool_mode_index" in out["detail"]


# --------------------------------------------------------------------------- baseline


def test_baseline_a_tool_mode_three_percent_off_fails_at_two_percent() -> None:
    shifted = model(truth.shifted_tool_mode(1.03))
    bad, ok = run([{"kind": "baseline", "max_frequency_shift": 0.02}, {"kind": "baseline", "max_frequency_shift": 0.05}],
                  sys=shifted)
    assert not bad["passed"] and ok["passed"]
    assert bad["value"]["frequency_shift"] == pytest.approx(0.03, rel=1e-6)
    same = one({"kind": "baseline", "max_frequency_shift": 0.02, "max_b_max_drop": 0.05})
    assert same["passed"] and same["value"]["frequency_shift"] == pytest.approx(0.0, abs=1e-12)


def test_baseline_b_max_drop() -> None:
    # the tool mode moved up 3 % at the same zeta: b_max = 2 k zeta (1 + zeta) grows with the
    # stiffness for a single mode; here the drop relative to the baseline is negative
    res = one({"kind": "baseline", "max_b_max_drop": 0.0}, sys=model(truth.shifted_tool_mode(1.03)))
    ev = res["evidence"]
    assert res["value"]["b_max_drop"] == pytest.approx((ev["b_max_baseline"] - ev["b_max_model"]) / ev["b_max_baseline"])
    assert res["passed"] == (ev["b_max_model"] >= ev["b_max_baseline"])
    lower = one({"kind": "baseline", "max_b_max_drop": 0.01}, sys=model(truth.shifted_tool_mode(0.9)))
    assert not lower["passed"] and lower["value"]["b_max_drop"] > 0.01


# --------------------------------------------------------------------------- controller


def test_controller_stabilising_within_limits_passes() -> None:
    res = one({"kind": "controller", "max_peak_effort": 2.0, "min_b_max": 300.0})
    assert res["passed"], res["detail"]
    assert res["value"]["max_real_part"] == pytest.approx(truth.closed_loop_max_real(-10.0), rel=1e-9)
    assert res["value"]["b_max"] > 300.0 and res["value"]["peak_effort"] < 2.0


def test_controller_unstable_closed_loop_fails() -> None:
    res = one({"kind": "controller", "max_peak_effort": 2.0}, ctrl_gain=10.0)
    assert truth.closed_loop_max_real(10.0) > 0
    assert not res["passed"] and res["value"]["stabilising"] is False
    assert res["value"]["max_real_part"] == pytest.approx(truth.closed_loop_max_real(10.0), rel=1e-9)
    assert "unstable" in res["detail"]


def test_controller_effort_limit_fails_on_a_strong_gain() -> None:
    res = one({"kind": "controller", "max_peak_effort": 2.0}, ctrl_gain=-50.0)
    assert not res["passed"] and res["value"]["stabilising"] and res["value"]["peak_effort"] > 2.0


def test_unverified_design_report_fails() -> None:
    doc = truth.controller_doc(-10.0)
    doc["verified"] = False
    policy = parse_policy({"name": "t", "subject": {"model": "m", "controller": "c"}, "check": [{"kind": "controller"}]})
    out = evaluate(policy, Subject(model(), controller=ControllerSpec.from_dict(doc))).to_dict()
    assert out["verdict"] == "rejected" and "not verified" in out["checks"][0]["detail"]


def test_verdict_is_approved_only_when_every_check_passes() -> None:
    policy = parse_policy({"name": "t", "subject": SUBJECT, "check": [{"kind": "stable"}, {"kind": "b_max", "min": 180}]})
    sub = Subject(model(), measured(), ControllerSpec.from_dict(truth.controller_doc(-10.0)), model())
    assert evaluate(policy, sub).verdict == "approved"
    policy2 = parse_policy({"name": "t", "subject": SUBJECT, "check": [{"kind": "stable"}, {"kind": "b_max", "min": 190}]})
    assert evaluate(policy2, sub).verdict == "rejected"


def test_controller_with_states_closed_loop_poles_by_direct_assembly() -> None:
    """A filtered derivative feedback xk' = -a xk + a dy_a, u = -g xk (a dynamic controller)."""
    a, g = 2000.0, 10.0
    doc = {"controller": {"A": [[-a]], "B": [[0.0, 0.0, a, 0.0]], "C": [[-g]], "D": [[0.0, 0.0, 0.0, 0.0]],
                          "inputs": truth.OUTPUTS, "outputs": ["u"]}}
    policy = parse_policy({"name": "t", "subject": {"model": "m", "controller": "c"},
                           "check": [{"kind": "controller", "min_b_max": 200.0}, {"kind": "stable"}]})
    ctrl, stable = evaluate(policy, Subject(model(), controller=ControllerSpec.from_dict(doc))).to_dict()["checks"]
    A, B = truth.matrices()
    Acl = np.block([[A, B[:, [0]] * -g], [a * np.eye(4)[[2]], np.array([[-a]])]])
    expect = float(np.max(np.linalg.eigvals(Acl).real))
    assert ctrl["passed"] and stable["passed"]
    assert ctrl["value"]["max_real_part"] == pytest.approx(expect, rel=1e-9)
    assert stable["evidence"]["closed_loop_max_real_part"] == pytest.approx(expect, rel=1e-9)
    assert "(1 states" in ctrl["detail"]
