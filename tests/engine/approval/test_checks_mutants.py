"""Each approval check's whole report entry (value, limit, unit, detail, evidence), pinned
where mutation testing found only ``passed`` checked (issue 18).

Numbers are checked against an independent computation (eigenvalues, a brute-force b_max,
the diagnosis run directly); the detail texts are the documented sentences, filled with
those numbers in the formats the report promises. Limits are tried exactly at the value
(a limit is inclusive) and on small hand-made models with one oscillatory mode.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np
import pytest

from app.engine import ENGINE_VERSION
from app.engine.approval.checks import (
    ApprovalResult,
    CheckResult,
    ControllerSpec,
    Subject,
    evaluate,
    json_ready,
    measurement_units,
    run_check,
    units_consistency,
)
from app.engine.approval.policy import PolicyError, parse_policy
from app.engine.core.fdata import parse_frf_csv
from app.engine.core.statespace import StateSpace
from app.engine.diagnose import diagnose
from tests import approval_truth as truth

SUBJECT = {"model": "m.json", "measurement": "s.csv", "measurement_units": {"length": "mm"},
           "controller": "c.json", "baseline": "b.json"}
NOTE_MM = "units: model and measurement both in mm/N (measurement units declared in the policy)"


def model(A: np.ndarray | None = None) -> StateSpace:
    return StateSpace.from_dict(truth.model_doc(A))


def measured(scale: float = 1.0, seed: int = 1, delay_s: float = 0.0, extra: bool = False,
             gain_y_a_u: float = 1.0) -> list[Any]:
    rows = truth.measurement_rows(delay_s=delay_s, scale=scale, seed=seed)
    if gain_y_a_u != 1.0:   # one channel off by a gain: the worst channel, not the last by name
        out = [rows[0]]
        for r in rows[1:]:
            f = r.split(",")
            if f[1:3] == ["y_a", "u"]:
                f[3], f[4] = repr(float(f[3]) * gain_y_a_u), repr(float(f[4]) * gain_y_a_u)
            out.append(",".join(f))
        rows = out
    if extra:   # a channel the model does not have (its response is NaN on the model side)
        rows += [r.replace(",y_t,w,", ",y_z,w,") for r in rows[1:] if ",y_t,w," in r]
    return parse_frf_csv("\n".join(rows) + "\n", truth.UNITS)


def oscillator(wn: float, zeta: float, *, units: dict[str, str] | None = None) -> StateSpace:
    """x'' + 2 zeta wn x' + wn^2 x = w, y_t = x: one pole pair of modulus wn exactly."""
    A = np.array([[0.0, 1.0], [-wn * wn, -2.0 * zeta * wn]])
    return StateSpace.from_arrays(A, [[0.0], [1.0]], [[1.0, 0.0]], None, ["w"], ["y_t"],
                                  units or {"length": "mm", "force": "N", "time": "s"})


def one(check: dict[str, Any], subject: Subject, index: int = 0) -> dict[str, Any]:
    checks = [{"kind": "stable"}] * index + [check]
    policy = parse_policy({"name": "t", "subject": SUBJECT, "check": checks})
    return run_check(policy.checks[index], subject).to_dict()


def brute_b_max(sys: StateSpace, output: str, input: str) -> tuple[float, float]:
    """b_max and chatter frequency by a dense grid and a golden-section polish (no engine code)."""
    g = sys.select([output], [input])
    w = np.geomspace(1.0, 1e5, 200001)

    def re(x: np.ndarray) -> np.ndarray:
        s = 1j * np.atleast_1d(x)
        return np.array([(g.C @ np.linalg.solve(si * np.eye(g.n_states) - g.A, g.B))[0, 0].real for si in s])

    # vectorised on the grid through the eigendecomposition
    lam, V = np.linalg.eig(g.A)
    cv, wb = (g.C @ V)[0], np.linalg.solve(V, g.B.astype(complex))[:, 0]
    G = (cv * wb)[None, :] / (1j * w[:, None] - lam[None, :])
    k = int(np.argmin(G.sum(axis=1).real))
    lo, hi = w[max(k - 1, 0)], w[min(k + 1, w.size - 1)]
    phi = (math.sqrt(5) - 1) / 2
    for _ in range(80):
        a, b = hi - phi * (hi - lo), lo + phi * (hi - lo)
        if re(a)[0] < re(b)[0]:
            hi = b
        else:
            lo = a
    wc = 0.5 * (lo + hi)
    return -1.0 / (2.0 * float(re(wc)[0])), wc


# --------------------------------------------------------------------------- stable


def test_stable_entry_of_a_stable_model() -> None:
    sys = model()
    w = float(np.max(np.linalg.eigvals(sys.A).real))
    got = one({"kind": "stable"}, Subject(sys))
    assert got == {"kind": "stable", "name": "check[0] stable", "passed": True, "value": pytest.approx(w, rel=1e-12),
                   "limit": 0.0, "unit": "1/s", "detail": f"model: largest Re p = {got['value']:.6g} 1/s (4 poles)",
                   "evidence": {"model_max_real_part": got["value"]}}


def test_stable_names_at_most_four_unstable_poles_and_only_those_at_or_right_of_zero() -> None:
    sys = StateSpace.from_arrays(np.diag([-1.0, 0.0, 2.0, 3.0, 4.0, 5.0, 6.0]), np.ones((7, 1)), np.ones((1, 7)))
    got = one({"kind": "stable"}, Subject(sys))
    poles = sys.poles()
    bad = [p for p in poles if p.real >= 0][:4]
    assert not got["passed"] and got["value"] == 6.0
    assert got["detail"] == ("model: largest Re p = 6 1/s (7 poles); unstable model poles "
                             + ", ".join(f"{complex(x):.4g}" for x in bad))
    assert "-1" not in got["detail"].split("poles ")[-1]


@pytest.mark.parametrize("a", [0.0, 0.5])
def test_a_pole_at_zero_or_slightly_right_is_not_stable(a: float) -> None:
    got = one({"kind": "stable"}, Subject(StateSpace.from_arrays([[a]], [[1.0]], [[1.0]])))
    assert not got["passed"] and got["value"] == a
    assert got["detail"].endswith(f"; unstable model poles {complex(a, 0):.4g}")


def test_stable_with_a_controller_reports_the_closed_loop() -> None:
    sys = model()
    spec = ControllerSpec.from_dict(truth.controller_doc(-10.0))
    got = one({"kind": "stable"}, Subject(sys, controller=spec))
    w1 = float(np.max(np.linalg.eigvals(sys.A).real))
    w2 = truth.closed_loop_max_real(-10.0)
    assert got["value"] == pytest.approx(max(w1, w2), rel=1e-9)
    assert got["evidence"] == {"model_max_real_part": pytest.approx(w1, rel=1e-12),
                               "closed_loop_max_real_part": pytest.approx(w2, rel=1e-9)}
    ev = got["evidence"]
    assert got["detail"] == (f"model: largest Re p = {ev['model_max_real_part']:.6g} 1/s (4 poles); closed loop "
                             f"with the controller: largest Re p = {ev['closed_loop_max_real_part']:.6g} 1/s")


def test_stable_check_of_a_model_without_y_t_and_w() -> None:
    # no y_t or w: the closed loop needs no cutting channel, it is formed on the named channels
    sys = StateSpace.from_arrays([[-1.0]], [[1.0, 1.0]], [[1.0]], None, ["u", "f"], ["y"])
    spec = ControllerSpec.from_dict({"K": [[-3.0]], "inputs": ["y"], "outputs": ["u"]})
    got = one({"kind": "stable"}, Subject(sys, controller=spec))
    assert got["evidence"]["closed_loop_max_real_part"] == pytest.approx(-4.0, rel=1e-12)
    # no input left for a cutting force: stability needs none, the closed loop is formed all the
    # same (it used to fail with "could not be computed: an input cannot be both control and
    # disturbance")
    sys = StateSpace.from_arrays([[-1.0]], [[1.0]], [[1.0]], None, ["u"], ["y"])
    got = one({"kind": "stable"}, Subject(sys, controller=spec))
    assert got["passed"] and got["evidence"]["closed_loop_max_real_part"] == pytest.approx(-4.0, rel=1e-12)
    # an unstable closed loop of such a model fails on its value: u = +3 y gives +2
    spec = ControllerSpec.from_dict({"K": [[3.0]], "inputs": ["y"], "outputs": ["u"]})
    got = one({"kind": "stable"}, Subject(sys, controller=spec))
    assert not got["passed"] and got["evidence"]["closed_loop_max_real_part"] == pytest.approx(2.0, rel=1e-12)


def test_closed_loop_of_a_dynamic_controller_with_a_direct_term_against_python_control() -> None:
    """A two-mode plant with D_yu != 0 and a first-order controller with Dk != 0, on the
    model's named channels (u2 drives, y2 is measured; the other channels stay open): the
    closed-loop poles against python-control's positive feedback of the u2 -> y2 channel."""
    import control

    A = np.array([[0.0, 1.0, 0.0, 0.0], [-4.0, -0.4, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0], [0.0, 0.0, -25.0, -1.0]])
    B = np.array([[0.0, 0.0], [1.0, 0.3], [0.0, 0.0], [0.5, 1.0]])
    C = np.array([[1.0, 0.0, 0.0, 0.0], [0.2, 0.0, 1.0, 0.1]])
    D = np.array([[0.0, 0.0], [0.0, 0.25]])
    sys = StateSpace.from_arrays(A, B, C, D, ["w", "u2"], ["y1", "y2"])
    Ak, Bk, Ck, Dk = [[-3.0]], [[1.0]], [[-2.0]], [[-0.8]]
    spec = ControllerSpec.from_dict({"A": Ak, "B": Bk, "C": Ck, "D": Dk, "inputs": ["y2"], "outputs": ["u2"]})
    got = one({"kind": "stable"}, Subject(sys, controller=spec))
    g = control.ss(A, B[:, [1]], C[[1], :], D[[1]][:, [1]])
    k = control.ss(Ak, Bk, Ck, Dk)
    expected = float(np.max(control.poles(control.feedback(g, k, sign=+1)).real))
    assert got["evidence"]["closed_loop_max_real_part"] == pytest.approx(expected, rel=1e-9)
    # I - Dk D_yu singular (Dk = 4 against D_yu = 0.25): refused with the reason, no number
    spec = ControllerSpec.from_dict({"K": [[4.0]], "inputs": ["y2"], "outputs": ["u2"]})
    got = one({"kind": "stable"}, Subject(sys, controller=spec))
    assert not got["passed"] and got["detail"] == "could not be computed: the loop is ill-posed: I - Dk D_yu is singular"


# --------------------------------------------------------------------------- fit


def test_fit_entry_with_overall_and_per_channel_limits() -> None:
    meas = measured(gain_y_a_u=1.2)
    sub = Subject(model(), meas)
    got = one({"kind": "fit", "max_nrmse": 0.5, "per_channel": {"y_t/w": 0.5}}, sub)
    per = got["evidence"]["per_channel_nrmse"]
    worst = max(per, key=lambda k: per[k])
    assert set(per) == {"y_a/u", "y_a/w", "y_t/u", "y_t/w"}
    assert worst != max(per)                     # the worst channel is not the alphabetically last
    assert got["evidence"] == {"per_channel_nrmse": per, "worst_channel": worst, "worst_channel_nrmse": per[worst]}
    assert got["passed"] and got["unit"] == "1" and got["limit"] == {"overall": 0.5, "y_t/w": 0.5}
    assert got["detail"] == (f"NRMSE {got['value']:.4g} over 4 channel(s); worst channel {worst} {per[worst]:.4g}; "
                             + NOTE_MM)
    # limits are inclusive: exactly at the value passes, just below fails and says why
    v, pw = got["value"], per["y_t/w"]
    assert one({"kind": "fit", "max_nrmse": v}, sub)["passed"]
    assert one({"kind": "fit", "per_channel": {"y_t/w": pw}}, sub)["passed"]
    bad = one({"kind": "fit", "max_nrmse": v / 2, "per_channel": {"y_t/w": pw / 2}}, sub)
    assert not bad["passed"] and bad["limit"] == {"overall": v / 2, "y_t/w": pw / 2}
    assert bad["detail"] == (f"NRMSE {v:.4g} over 4 channel(s); worst channel {worst} {per[worst]:.4g}; failed: "
                             f"overall NRMSE {v:.4g} > {v / 2:g}, y_t/w NRMSE {pw:.4g} > {pw / 2:g}; " + NOTE_MM)
    only = one({"kind": "fit", "max_nrmse": 0.5}, sub)
    assert only["limit"] == 0.5


def test_fit_takes_the_worst_of_several_excitation_levels_per_channel() -> None:
    noisy = measured(seed=3)[0]
    clean_rows = truth.measurement_rows(seed=4)
    # the second level: far less noise (the std column scaled down as well)
    text = "\n".join(clean_rows) + "\n"
    quiet = parse_frf_csv(text, truth.UNITS)[0]
    lv1 = one({"kind": "fit", "max_nrmse": 0.5}, Subject(model(), [noisy]))["evidence"]["per_channel_nrmse"]
    lv2 = one({"kind": "fit", "max_nrmse": 0.5}, Subject(model(), [quiet]))["evidence"]["per_channel_nrmse"]
    both = one({"kind": "fit", "max_nrmse": 0.5}, Subject(model(), [noisy, quiet]))
    assert both["evidence"]["per_channel_nrmse"] == {k: max(lv1[k], lv2[k]) for k in lv1}
    assert "(worst of 2 excitation levels)" in both["detail"]
    assert "excitation levels" not in one({"kind": "fit", "max_nrmse": 0.5}, Subject(model(), [quiet]))["detail"]


@pytest.mark.parametrize(("scale", "hint"), [(1e3, "1e3"), (1e-3, "1e-3"), (1e6, "1e6"), (1e9, "1e9"),
                                             (1.0, None), (10.0, None), (10 ** 3.5, None)])
def test_fit_hints_at_a_power_of_1000_only(scale: float, hint: str | None) -> None:
    got = one({"kind": "fit", "max_nrmse": 0.05}, Subject(model(), measured(scale=scale, extra=True)))
    if hint is None:
        assert "times the model" not in got["detail"]
    else:
        assert got["detail"].endswith(f"; the measurement is about {hint} times the model: are "
                                      "subject.measurement_units right? (lengths: m, mm, um)")


def test_units_consistency_note_and_factor() -> None:
    fd = measured()[0]
    note, f = units_consistency(model(), fd, "stored with the measurement")
    assert f == 1.0 and note == "units: model and measurement both in mm/N (measurement units stored with the measurement)"
    sys_m = StateSpace.from_dict(truth.model_doc(units={"length": "m", "force": "N", "time": "s"}))
    note, f = units_consistency(sys_m, fd, "x")
    assert f == pytest.approx(1000.0) and note == ("units: model in m/N, measurement in mm/N (measurement units x); "
                                                   "the model's response is scaled by 1000 before comparing")


def test_measurement_units_sources() -> None:
    assert measurement_units({"length": "mm"}, None, False)[1] == "declared in the policy (a CSV carries none)"
    assert measurement_units(None, {"length": "mm"}, True) == (
        {"length": "mm", "force": "N", "time": "s"}, "stored with the measurement")
    assert measurement_units({"length": "mm"}, {"length": "mm"}, True)[1] == \
        "stored with the measurement, as declared in the policy"
    with pytest.raises(PolicyError) as err:
        measurement_units({"length": "m"}, {"length": "mm"}, True)
    assert err.value.field == "subject.measurement_units"


# --------------------------------------------------------------------------- diagnosis


def test_diagnosis_entry_against_the_diagnosis_run_directly() -> None:
    meas = measured(delay_s=2e-4)
    sys = model()
    rep = diagnose(sys, list(meas))
    got = one({"kind": "diagnosis", "allow": []}, Subject(sys, meas))
    effects = [{"kind": e["kind"], "parameters": e["parameters"], "nrmse_after": e["error_after"]["nrmse"]}
               for e in rep.effects]
    found = [e["kind"] for e in rep.effects]
    assert "time_delay" in found
    worst = max(rep.error_before["per_channel"], key=lambda c: c["nrmse"])
    assert got["evidence"] == json_ready({
        "verdict": rep.verdict, "effects": effects, "not_allowed": found, "noise_level": rep.noise_level,
        "nrmse_before": rep.error_before["nrmse"], "nrmse_after": rep.error_after["nrmse"],
        "worst_channel": f"{worst['output']}/{worst['input']}"})
    assert not got["passed"] and got["value"] == found and got["limit"] == [] and got["unit"] is None

    def short(v: Any) -> str:
        return f"{v:.4g}" if isinstance(v, float) else str(v)

    named = "; ".join(f"{e['kind']} ({', '.join(f'{k}={short(v)}' for k, v in e['parameters'].items())})"
                      for e in effects)
    assert got["detail"] == (f"{rep.verdict}; effects found: {named}; not allowed: {', '.join(found)}; NRMSE before "
                             f"{rep.error_before['nrmse']:.4g}, after {rep.error_after['nrmse']:.4g}, noise level "
                             f"{rep.noise_level:.4g}; {NOTE_MM}")
    ok = one({"kind": "diagnosis", "allow": found}, Subject(sys, meas))
    assert ok["passed"] == bool(rep.residual_test_after.get("explained"))


def test_diagnosis_of_noise_only_names_none() -> None:
    meas = measured()
    got = one({"kind": "diagnosis", "allow": []}, Subject(model(), meas))
    assert got["passed"] and got["value"] == [] and "effects found: none;" in got["detail"]
    assert "not allowed" not in got["detail"] and "still more than noise" not in got["detail"]
    assert "times the model" not in got["detail"]


# --------------------------------------------------------------------------- b_max


def test_b_max_entry_on_a_channel_other_than_the_default() -> None:
    sys = model()
    bm, wc = brute_b_max(sys, "y_a", "w")
    got = one({"kind": "b_max", "output": "y_a", "input": "w", "min": 1.0}, Subject(sys))
    assert got["value"] == pytest.approx(bm, rel=1e-6)
    assert got["evidence"]["chatter_frequency_rad_s"] == pytest.approx(wc, rel=1e-4)
    assert got["unit"] == "N/mm" and got["limit"] == 1.0 and got["passed"]
    assert got["detail"] == (f"b_max of y_a/w = {got['value']:.6g} N/mm at the chatter frequency "
                             f"{got['evidence']['chatter_frequency_rad_s']:.6g} rad/s (>= 1)")
    assert one({"kind": "b_max", "output": "y_a", "input": "w", "min": got["value"]}, Subject(sys))["passed"]
    low = one({"kind": "b_max", "output": "y_a", "input": "w", "min": 2 * got["value"]}, Subject(sys))
    assert not low["passed"] and low["detail"].endswith(f"rad/s (< {2 * got['value']:g})")


def test_a_check_that_cannot_be_computed_keeps_its_limit() -> None:
    sub = Subject(model(truth.unstable_A()))
    got = one({"kind": "b_max", "min": 5.0}, sub, index=2)
    assert got["kind"] == "b_max" and got["name"] == "check[2] b_max" and got["passed"] is False
    assert got["limit"] == 5.0 and got["value"] is None and got["unit"] is None and got["evidence"] == {}
    assert got["detail"].startswith("could not be computed: ")
    got = one({"kind": "damping", "omega_rad_s": 1.0, "min_zeta": 0.3}, sub)
    assert got["limit"] == 0.3 and got["detail"].startswith("could not be computed: no mode within 0.05")


# --------------------------------------------------------------------------- damping


def test_damping_entry_by_frequency_and_by_name() -> None:
    sys = oscillator(100.0, 0.02)
    got = one({"kind": "damping", "omega_rad_s": 100.0, "min_zeta": 0.01}, Subject(sys))
    assert got["value"] == pytest.approx(0.02, rel=1e-12) and got["unit"] == "1" and got["limit"] == 0.01
    rule = "the mode nearest 100 rad/s (within 0.05)"
    p = complex(-2.0, 100.0 * math.sqrt(1 - 0.02 ** 2))
    assert got["evidence"] == {"omega_n_rad_s": pytest.approx(100.0, rel=1e-12),
                               "pole": [pytest.approx(p.real, rel=1e-10), pytest.approx(p.imag, rel=1e-12)],
                               "rule": rule}
    assert got["detail"] == f"the mode at 100 rad/s has zeta {got['value']:.5g} (>= 0.01); chosen as {rule}"
    assert one({"kind": "damping", "omega_rad_s": 100.0, "min_zeta": got["value"]}, Subject(sys))["passed"]
    low = one({"kind": "damping", "omega_rad_s": 100.0, "min_zeta": 0.03}, Subject(sys))
    assert not low["passed"] and "(< 0.03)" in low["detail"]
    named = one({"kind": "damping", "mode": "tool", "min_zeta": 0.01}, Subject(model()))
    assert named["detail"].startswith("the tool mode at ")


# --------------------------------------------------------------------------- baseline


def test_baseline_entry_on_one_mode_models() -> None:
    base, new = oscillator(100.0, 0.05), oscillator(103.0, 0.05)
    got = one({"kind": "baseline", "max_b_max_drop": 0.5, "max_frequency_shift": 0.05}, Subject(new, baseline=base))
    # one degree of freedom: b_max = 2 k zeta (1 + zeta) with k = wn^2 (unit mass)
    b0, b1 = 2 * 100.0 ** 2 * 0.05 * 1.05, 2 * 103.0 ** 2 * 0.05 * 1.05
    drop = (b0 - b1) / b0
    assert got["passed"] and got["unit"] == "relative"
    assert got["value"] == {"b_max_drop": pytest.approx(drop, rel=1e-6), "frequency_shift": pytest.approx(0.03, rel=1e-9)}
    assert got["limit"] == {"max_b_max_drop": 0.5, "max_frequency_shift": 0.05}
    ev = got["evidence"]
    assert ev["b_max_baseline"] == pytest.approx(b0, rel=1e-6) and ev["b_max_model"] == pytest.approx(b1, rel=1e-6)
    assert ev["modes"] == [{"baseline_omega_rad_s": pytest.approx(100.0), "model_omega_rad_s": pytest.approx(103.0),
                            "relative_shift": pytest.approx(0.03)}]
    d, s = got["value"]["b_max_drop"], got["value"]["frequency_shift"]
    assert got["detail"] == (f"b_max {ev['b_max_baseline']:.6g} -> {ev['b_max_model']:.6g} (relative drop {d:.4g}); "
                             f"largest mode shift {s:.4g} (mode 1 of 1: 100 -> 103 rad/s)")
    # inclusive limits
    at = one({"kind": "baseline", "max_b_max_drop": max(d, 0.0), "max_frequency_shift": s}, Subject(new, baseline=base))
    assert at["passed"]
    bad = one({"kind": "baseline", "max_frequency_shift": 0.01}, Subject(new, baseline=base))
    assert not bad["passed"] and bad["detail"].endswith(f"; failed: mode 1 moved by {s:.4g} > 0.01")
    worse = one({"kind": "baseline", "max_b_max_drop": 0.01}, Subject(oscillator(100.0, 0.03), baseline=base))
    dd = worse["value"]["b_max_drop"]
    assert not worse["passed"] and worse["detail"].endswith(f"; failed: b_max dropped by {dd:.4g} > 0.01")


def test_baseline_names_the_mode_that_moved_most() -> None:
    def two(w1: float, w2: float) -> StateSpace:
        A = np.zeros((4, 4))
        A[:2, :2] = [[0, 1], [-w1 ** 2, -0.1 * w1]]
        A[2:, 2:] = [[0, 1], [-w2 ** 2, -0.1 * w2]]
        return StateSpace.from_arrays(A, [[0], [1], [0], [1]], [[1, 0, 1, 0]], None, ["w"], ["y_t"])

    got = one({"kind": "baseline", "max_frequency_shift": 0.01}, Subject(two(100.0, 330.0), baseline=two(100.0, 300.0)))
    assert got["detail"] == ("largest mode shift 0.1 (mode 2 of 2: 300 -> 330 rad/s); "
                             "failed: mode 2 moved by 0.1 > 0.01")
    assert [m["relative_shift"] for m in got["evidence"]["modes"]] == [pytest.approx(0.0, abs=1e-12),
                                                                      pytest.approx(0.1)]


def test_baseline_b_max_on_the_checked_channel() -> None:
    base = model()
    new = model(truth.shifted_tool_mode(1.01))
    got = one({"kind": "baseline", "output": "y_a", "input": "w", "max_b_max_drop": 0.5}, Subject(new, baseline=base))
    assert got["evidence"]["b_max_baseline"] == pytest.approx(brute_b_max(base, "y_a", "w")[0], rel=1e-6)
    assert got["evidence"]["b_max_model"] == pytest.approx(brute_b_max(new, "y_a", "w")[0], rel=1e-6)


def test_baseline_without_an_oscillatory_mode_cannot_be_computed() -> None:
    real = StateSpace.from_arrays([[-1.0]], [[1.0]], [[1.0]], None, ["w"], ["y_t"])
    for sub in (Subject(real, baseline=oscillator(100.0, 0.05)), Subject(oscillator(100.0, 0.05), baseline=real)):
        got = one({"kind": "baseline", "max_frequency_shift": 0.1}, sub)
        assert not got["passed"] and "no oscillatory mode" in got["detail"]


# --------------------------------------------------------------------------- controller


def test_controller_entry_against_a_direct_closed_loop() -> None:
    from app.engine.synthesis.design import cutting_metrics
    from app.engine.synthesis.plant import from_model

    sys = model()
    spec = ControllerSpec.from_dict(truth.controller_doc(-10.0))
    got = one({"kind": "controller", "max_peak_effort": 2.0, "min_b_max": 1.0}, Subject(sys, controller=spec))
    plant = from_model(sys, {"control": ["u"], "disturbance": ["w"], "performance": ["y_t"], "measured": truth.OUTPUTS,
                             "cutting_output": "y_t", "cutting_input": "w"})
    m = cutting_metrics(plant, spec.controller)
    worst = truth.closed_loop_max_real(-10.0)
    assert got["passed"]
    assert got["value"] == {"stabilising": True, "max_real_part": pytest.approx(worst, rel=1e-9),
                            "peak_effort": pytest.approx(m["peak_control_per_cutting_force"], rel=1e-9),
                            "b_max": pytest.approx(m["b_max"], rel=1e-9)}
    assert got["limit"] == {"stabilising": True, "max_peak_effort": 2.0, "min_b_max": 1.0}
    assert got["unit"] == "effort: force/force; b_max: N/mm"
    assert got["evidence"] == json_ready({"verified": True, "tool_mode_zeta": m["tool_mode_zeta"],
                                          "tool_mode_frequency_rad_s": m["tool_mode_frequency_rad_s"]})
    v = got["value"]
    assert got["detail"] == (f"closed loop of the model and the controller (0 states, u = u from "
                             f"{','.join(truth.OUTPUTS)}): largest Re p = {v['max_real_part']:.6g} 1/s; peak effort "
                             f"||T_u,w||_inf = {v['peak_effort']:.5g}; b_max of y_t/w = {v['b_max']:.6g} N/mm")
    # inclusive limits, and both failures named
    assert one({"kind": "controller", "max_peak_effort": v["peak_effort"], "min_b_max": v["b_max"]},
               Subject(sys, controller=spec))["passed"]
    bad = one({"kind": "controller", "max_peak_effort": v["peak_effort"] / 2, "min_b_max": 2 * v["b_max"]},
              Subject(sys, controller=spec))
    assert bad["detail"].endswith(f"; failed: peak effort {v['peak_effort']:.5g} > {v['peak_effort'] / 2:g}, "
                                  f"b_max {v['b_max']:.6g} < {2 * v['b_max']:g}")


def test_controller_unstable_closed_loop_entry() -> None:
    sys = model()
    spec = ControllerSpec.from_dict(truth.controller_doc(10.0))
    got = one({"kind": "controller", "max_peak_effort": 2.0, "min_b_max": 1.0}, Subject(sys, controller=spec))
    lam = np.linalg.eigvals(truth.matrices()[0] + truth.matrices()[1][:, [0]] @ np.array([[0, 0, 10.0, 0]]))
    bad = [p for p in lam if p.real >= 0]
    assert got["value"] == {"stabilising": False, "max_real_part": pytest.approx(max(p.real for p in lam), rel=1e-9)}
    assert got["limit"] == {"stabilising": True, "max_peak_effort": 2.0, "min_b_max": 1.0}
    assert got["unit"] is None and got["evidence"] == {"verified": True}
    assert got["detail"].endswith("; failed: the closed loop is unstable")
    listed = got["detail"].split("unstable poles ")[1].split(";")[0].split(", ")
    assert len(listed) == len(bad) and all(complex(x).real >= 0 for x in listed)


def test_controller_many_unstable_poles_lists_four() -> None:
    sys = StateSpace.from_arrays(np.diag([1.0, 2.0, 3.0, 4.0, 5.0]), np.ones((5, 2)), np.eye(5)[:1], None,
                                 ["u", "w"], ["y_t"])
    spec = ControllerSpec.from_dict({"K": [[0.0]], "inputs": ["y_t"], "outputs": ["u"]})
    got = one({"kind": "controller"}, Subject(sys, controller=spec))
    assert len(got["detail"].split("unstable poles ")[1].split(";")[0].split(", ")) == 4


def test_controller_without_a_stability_limit_names_the_units_of_the_model() -> None:
    # first-order closed loop: Re G > 0 everywhere, so b_max is infinite and has no unit of its own
    sys = StateSpace.from_arrays([[-1.0]], [[1.0, 1.0]], [[1.0]], None, ["u", "w"], ["y_t"],
                                 {"length": "um", "force": "kN", "time": "s"})
    spec = ControllerSpec.from_dict({"K": [[-1.0]], "inputs": ["y_t"], "outputs": ["u"]})
    got = one({"kind": "controller", "min_b_max": 1.0}, Subject(sys, controller=spec))
    assert got["passed"] and got["value"]["b_max"] is None          # inf in JSON
    assert got["unit"] == "effort: force/force; b_max: kN/um"


def test_an_unverified_design_fails_even_when_stable() -> None:
    doc = truth.controller_doc(-10.0) | {"verified": False}
    got = one({"kind": "controller"}, Subject(model(), controller=ControllerSpec.from_dict(doc)))
    assert not got["passed"] and got["evidence"]["verified"] is False
    assert "the design report says the controller was not verified" in got["detail"]


# --------------------------------------------------------------------------- the controller file


def test_controller_file_forms() -> None:
    K = {"K": [[1.0, 2.0]], "inputs": ["a", "b"], "outputs": ["u"]}
    assert ControllerSpec.from_dict(K).verified is None
    assert ControllerSpec.from_dict({"controller": K}).verified is None
    assert ControllerSpec.from_dict({"controller": K, "result": {"verified": True}}).verified is True
    assert ControllerSpec.from_dict({"controller": K, "result": {"verified": "yes"}}).verified is None
    assert ControllerSpec.from_dict({"controller": K, "verified": False, "result": {"verified": True}}).verified is False
    assert ControllerSpec.from_dict({"controller": K, "result": None}).verified is None
    c = ControllerSpec.from_dict(K).controller
    np.testing.assert_array_equal(c.Dk, [[1.0, 2.0]])
    assert c.Dk.dtype == np.float64 and c.order == 0
    dyn = {"A": [[-1.0, 0.5], [0.0, -2.0]], "B": [[1.0], [0.0]], "C": [[0.0, 3.0]], "D": [[4.0]],
           "inputs": ["y"], "outputs": ["u"]}
    c = ControllerSpec.from_dict(dyn).controller
    np.testing.assert_array_equal(c.Ak, dyn["A"])
    np.testing.assert_array_equal(c.Bk, dyn["B"])
    np.testing.assert_array_equal(c.Ck, dyn["C"])
    np.testing.assert_array_equal(c.Dk, dyn["D"])
    assert c.Ak.dtype == c.Bk.dtype == c.Ck.dtype == c.Dk.dtype == np.float64


@pytest.mark.parametrize("doc", [
    [1], {"K": [[1.0]], "inputs": ["y"]}, {"K": [[1.0]], "outputs": ["u"]}, {"K": [[1.0]]},
    {"K": [[1.0]], "inputs": "y", "outputs": ["u"]}, {"K": [[1.0]], "inputs": ["y"], "outputs": "u"},
    {"K": [[1.0]], "inputs": [1], "outputs": ["u"]}, {"K": [[1.0, 2.0]], "inputs": ["y"], "outputs": ["u"]},
    {"A": [1.0], "B": [[1.0]], "C": [[1.0]], "D": [[0.0]], "inputs": ["y"], "outputs": ["u"]},
    {"A": [[1.0, 0.0]], "B": [[1.0]], "C": [[1.0]], "D": [[0.0]], "inputs": ["y"], "outputs": ["u"]},
    {"A": [[-1.0, 0.0], [0.0, -1.0]], "B": [[1.0, 0.0, 0.0]], "C": [[1.0, 0.0]], "D": [[0.0]], "inputs": ["y"],
     "outputs": ["u"]},
    {"A": [[-1.0]], "B": [[1.0]], "C": [[1.0]], "inputs": ["y"], "outputs": ["u"]},
    {"K": [[float("nan")]], "inputs": ["y"], "outputs": ["u"]},
    {"controller": [1]},
])
def test_what_is_not_a_controller_is_refused_naming_the_entry(doc: Any) -> None:
    with pytest.raises(PolicyError) as err:
        ControllerSpec.from_dict(doc, field="subject.controller_id")
    assert err.value.field == "subject.controller_id"


@pytest.mark.parametrize("name", ["A", "B", "C", "D"])
def test_a_non_finite_matrix_is_named(name: str) -> None:
    doc: dict[str, Any] = {"A": [[-1.0]], "B": [[1.0]], "C": [[1.0]], "D": [[0.0]], "inputs": ["y"], "outputs": ["u"]}
    doc[name] = [[float("inf")]]
    with pytest.raises(PolicyError, match=f"controller {name} has non-finite entries"):
        ControllerSpec.from_dict(doc)


# --------------------------------------------------------------------------- bind


def _policy(checks: list[dict[str, Any]]) -> Any:
    return parse_policy({"name": "t", "subject": SUBJECT, "check": checks})


def test_bind_refuses_a_measurement_that_shares_no_channel() -> None:
    # the outputs match but the inputs do not (and the other way round): no shared channel
    rows = ["omega_rad_s,output,input,real,imag,std", "10,y_t,q,1,0,0.1", "20,y_t,q,1,0,0.1",
            "10,z,w,1,0,0.1", "20,z,w,1,0,0.1"]
    fd = parse_frf_csv("\n".join(rows) + "\n", truth.UNITS)
    with pytest.raises(PolicyError) as err:
        evaluate(_policy([{"kind": "fit", "max_nrmse": 0.1}]), Subject(model(), fd))
    assert err.value.field == "subject.measurement"


def test_bind_per_channel_counts_only_channels_both_have() -> None:
    rows = ["omega_rad_s,output,input,real,imag,std", "10,y_t,q,1,0,0.1", "20,y_t,q,1,0,0.1",
            "10,y_t,w,1,0,0.1", "20,y_t,w,1,0,0.1"]
    fd = parse_frf_csv("\n".join(rows) + "\n", truth.UNITS)
    with pytest.raises(PolicyError) as err:
        evaluate(_policy([{"kind": "fit", "per_channel": {"y_t/q": 0.1}}]), Subject(model(), fd))
    assert err.value.field == 'check[0].per_channel."y_t/q"'


def test_bind_checks_baseline_channels_only_for_a_baseline_check() -> None:
    base = StateSpace.from_arrays([[-1.0]], [[1.0]], [[1.0]], None, ["w"], ["y_q"])
    with pytest.raises(PolicyError) as err:
        evaluate(_policy([{"kind": "baseline", "max_b_max_drop": 0.5}]), Subject(model(), baseline=base))
    assert err.value.field == "check[0].output" and "the baseline has no output" in str(err.value)
    # a b_max check does not look at the baseline
    res = evaluate(_policy([{"kind": "b_max", "min": 1.0}]), Subject(model(), baseline=base))
    assert res.checks[0].kind == "b_max"


def test_bind_names_the_damping_mode_field() -> None:
    sys = StateSpace.from_arrays([[-1.0]], [[1.0]], [[1.0]], None, ["w"], ["y_t"])
    with pytest.raises(PolicyError) as err:
        evaluate(_policy([{"kind": "damping", "mode": "tool", "output": "y_t", "min_zeta": 0.01}]), Subject(sys))
    assert err.value.field == "check[0].mode" and str(err.value).startswith("check[0].mode: ")
    assert len(str(err.value)) > len("check[0].mode: ") + 10


# --------------------------------------------------------------------------- results


def test_approval_result_dict_and_duration() -> None:
    sys = oscillator(100.0, 0.05)
    pol = _policy([{"kind": "stable"}])
    sub = Subject(sys, description={"model": "m.json", "level": np.float64(2.0)})
    t0 = time.perf_counter()
    res = evaluate(pol, sub)
    elapsed = time.perf_counter() - t0
    assert 0.0 <= res.duration_s <= elapsed
    d = res.to_dict()
    assert d == {"verdict": "approved", "policy": "t", "policy_sha256": pol.sha256, "checks": [res.checks[0].to_dict()],
                 "subject": {"model": "m.json", "level": 2.0}, "engine_version": ENGINE_VERSION}
    assert type(d["subject"]["level"]) is float
    failing = ApprovalResult("p", "s", (CheckResult(0, "stable", "x", False, None, None, None, ""),), {}, 0.0)
    assert failing.verdict == "rejected"


def test_json_ready() -> None:
    got = json_ready({"a": np.float64(np.inf), 1: [np.int64(3), np.bool_(True), -math.inf, math.nan, 1.5], "s": "x"})
    assert got == {"a": None, "1": [3, True, None, None, 1.5], "s": "x"}
    assert type(got["1"][0]) is int and type(got["1"][1]) is bool


# --------------------------------------------------------------------------- second round


def test_b_max_and_baseline_on_a_channel_with_another_input() -> None:
    sys = model()
    bm, _ = brute_b_max(sys, "y_t", "u")
    got = one({"kind": "b_max", "output": "y_t", "input": "u", "min": 1.0}, Subject(sys))
    assert got["value"] == pytest.approx(bm, rel=1e-6)
    new = model(truth.shifted_tool_mode(1.01))
    got = one({"kind": "baseline", "output": "y_t", "input": "u", "max_b_max_drop": 0.5}, Subject(new, baseline=sys))
    assert got["evidence"]["b_max_baseline"] == pytest.approx(bm, rel=1e-6)
    assert got["evidence"]["b_max_model"] == pytest.approx(brute_b_max(new, "y_t", "u")[0], rel=1e-6)


def test_a_b_max_drop_exactly_at_the_limit_passes() -> None:
    base, new = oscillator(100.0, 0.05), oscillator(100.0, 0.03)
    d = one({"kind": "baseline", "max_b_max_drop": 0.9}, Subject(new, baseline=base))["value"]["b_max_drop"]
    assert d == pytest.approx(1 - (0.03 * 1.03) / (0.05 * 1.05), rel=1e-6)
    assert one({"kind": "baseline", "max_b_max_drop": d}, Subject(new, baseline=base))["passed"]


def test_bind_does_not_check_the_channel_of_a_damping_check() -> None:
    # the damping check's output/input are kept for the signature; mode names do not depend on them
    got = one({"kind": "damping", "output": "nope", "omega_rad_s": 100.0, "min_zeta": 0.01},
              Subject(oscillator(100.0, 0.02)))
    res = evaluate(_policy([{"kind": "damping", "output": "nope", "omega_rad_s": 100.0, "min_zeta": 0.01}]),
                   Subject(oscillator(100.0, 0.02)))
    assert got["passed"] and res.checks[0].passed


@pytest.mark.parametrize(("poles", "listed"), [([0.0, -1.0], ["0+0j"]), ([0.0, 0.5], ["0+0j", "0.5+0j"]),
                                                ([0.5, -1.0], ["0.5+0j"])])
def test_controller_closed_loop_poles_at_and_just_right_of_zero(poles: list[float], listed: list[str]) -> None:
    n = len(poles)
    sys = StateSpace.from_arrays(np.diag(poles), np.ones((n, 2)), np.eye(n)[:1], None, ["u", "w"], ["y_t"])
    spec = ControllerSpec.from_dict({"K": [[0.0]], "inputs": ["y_t"], "outputs": ["u"]})
    got = one({"kind": "controller", "max_peak_effort": 1.0}, Subject(sys, controller=spec))
    assert got["value"] == {"stabilising": False, "max_real_part": max(poles)}
    assert not got["passed"]
    shown = got["detail"].split("unstable poles ")[1].split(";")[0].split(", ")
    assert sorted(complex(x).real for x in shown) == sorted(complex(x).real for x in listed)


def test_fit_per_channel_worst_over_levels_in_either_order() -> None:
    delayed, clean = measured(delay_s=3e-4)[0], measured(seed=5)[0]
    a = one({"kind": "fit", "max_nrmse": 5.0}, Subject(model(), [delayed]))["evidence"]["per_channel_nrmse"]
    b = one({"kind": "fit", "max_nrmse": 5.0}, Subject(model(), [clean]))["evidence"]["per_channel_nrmse"]
    assert all(a[k] > b[k] for k in a)
    for levels in ([delayed, clean], [clean, delayed]):
        got = one({"kind": "fit", "max_nrmse": 5.0}, Subject(model(), levels))["evidence"]["per_channel_nrmse"]
        assert got == a


def test_controller_file_defaults() -> None:
    with pytest.raises(PolicyError) as err:
        ControllerSpec.from_dict([1])
    assert err.value.field == "subject.controller"
    c = ControllerSpec.from_dict({"K": [[1, 2]], "inputs": ["a", "b"], "outputs": ["u"]}).controller
    assert c.Dk.dtype == np.float64
    c = ControllerSpec.from_dict({"A": [[-1]], "B": [[1]], "C": [[2]], "D": [[0]], "inputs": ["y"],
                                  "outputs": ["u"]}).controller
    assert c.Ak.dtype == c.Bk.dtype == c.Ck.dtype == c.Dk.dtype == np.float64


@pytest.mark.parametrize("result", ["yes", [1], 3])
def test_a_design_report_whose_result_is_not_an_object_is_ignored(result: Any) -> None:
    K = {"K": [[1.0]], "inputs": ["y"], "outputs": ["u"]}
    assert ControllerSpec.from_dict({"controller": K, "result": result}).verified is None
