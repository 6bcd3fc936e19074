"""The diagnosis entry point and its report (app/engine/diagnose/diagnosis.py) on a one-mode model.

The model is a single mode ``G = wn^2 / (s^2 + 2 zeta wn s + wn^2)`` (static gain 1, wn = 100 rad/s,
zeta = 0.1); the measurements are made in the tests from its closed-form response with a known
sensor gain, delay or frequency shift and complex Gaussian noise of the stated level. Checked against
the closed forms: the least-squares gain and its variance ``1 / (2 sum |G|^2 / sigma^2)``, the
chi-square ``2 sum |R / sigma|^2``, ``b_max = 2 k zeta (1 + zeta)`` and the chatter frequency
``wn sqrt(1 + 2 zeta)`` of a single mode (seed, section 2.3), the poles ``-zeta wn +/- j wn sqrt(1 -
zeta^2)`` and the error figures summed by hand.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from app.engine.core.errors import InvalidParameterError, NonFiniteError
from app.engine.core.fdata import FrequencyData
from app.engine.core.statespace import StateSpace
from app.engine.diagnose import diagnosis as dg
from app.engine.diagnose.diagnosis import DiagnosisReport, diagnose

WN, ZETA = 100.0, 0.1
OMEGA = np.geomspace(10.0, 1000.0, 200)
SD = 0.01


def mode(wn=WN, zeta=ZETA, out="y_t", inp="w") -> StateSpace:
    return StateSpace.from_arrays([[0, 1], [-wn**2, -2 * zeta * wn]], [[0], [wn**2]], [[1.0, 0]],
                                  inputs=[inp], outputs=[out])


def G(omega=OMEGA, wn=WN, zeta=ZETA):
    s = 1j * omega
    return wn**2 / (s**2 + 2 * zeta * wn * s + wn**2)


def meas(g, seed=0, sd=SD, mult=1.0, std=True, level=None, out="y_t", inp="w", omega=OMEGA):
    rng = np.random.default_rng(seed)
    n = sd / np.sqrt(2) * (rng.standard_normal(g.size) + 1j * rng.standard_normal(g.size))
    return FrequencyData(omega, ((out, inp),), (g + mult * n)[None, :],
                         std=np.full((1, g.size), sd) if std else None, excitation_level=level)


def bmax_closed(k=1.0, zeta=ZETA):
    return 2 * k * zeta * (1 + zeta)


# --- requests --------------------------------------------------------------------------------------------

def test_check_request() -> None:
    assert dg._check_request(None, None) == (list(dg.ALL_KINDS), dg.DEFAULT_MAX_EFFECTS)
    assert dg._check_request(["sensor_gain", "time_delay", "sensor_gain"], 3) == (["sensor_gain", "time_delay"], 3)
    assert dg._check_request(("input_gain",), np.int64(8)) == (["input_gain"], 8)
    assert dg._check_request(["input_gain"], 1)[1] == 1
    for bad, msg in (("sensor_gain", "effects must be a list of effect kinds"),
                     (["sensor_gain", 3], "effects must be a list of effect kinds"),
                     ([], r"effects must name at least one kind \(or be omitted\)")):
        with pytest.raises(InvalidParameterError, match=f"^{msg}$") as e:
            dg._check_request(bad, None)
        assert e.value.field == "effects"
    with pytest.raises(InvalidParameterError) as e:
        dg._check_request(["sensor_gain", "warp_drive", "x"], None)
    assert e.value.field == "effects" and "['warp_drive', 'x']" in str(e.value)
    for bad in (True, 2.0, "3", 0, 9, -1):
        with pytest.raises(InvalidParameterError) as e:
            dg._check_request(None, bad)
        assert e.value.field == "max_effects"
    for bad in (True, 2.0, "3"):
        with pytest.raises(InvalidParameterError, match="^max_effects must be an integer$"):
            dg._check_request(None, bad)
    assert "1..8" in str(pytest.raises(InvalidParameterError, dg._check_request, None, 9).value)


def test_diagnose_refuses_bad_arguments() -> None:
    fd = meas(G())
    for a in (0.0, 0.5, -0.1, 0.7):
        with pytest.raises(InvalidParameterError, match=r"^alpha must lie in \(0, 0\.5\)$") as e:
            diagnose(mode(), [fd], effects=["sensor_gain"], alpha=a)
        assert e.value.field == "alpha"
    for p in (0, 11, True, 2.0):
        with pytest.raises(InvalidParameterError, match=r"^pade_order must be an integer in 1\.\.10$") as e:
            diagnose(mode(), [fd], effects=["sensor_gain"], pade_order=p)
        assert e.value.field == "pade_order"
    for p in (1, 10, np.int64(3)):
        diagnose(mode(), [fd], effects=["sensor_gain"], pade_order=p)
    with pytest.raises(InvalidParameterError) as e:
        diagnose(mode(), [fd], effects=["nope"])
    assert e.value.field == "effects"
    with pytest.raises(InvalidParameterError) as e:
        diagnose(mode(), [fd], max_effects=0)
    assert e.value.field == "max_effects"


# --- a sensor gain, found and reported ------------------------------------------------------------------

def test_a_sensor_gain_found_and_reported_against_the_closed_forms() -> None:
    g = G()
    fd = meas(1.2 * g, seed=1)
    rep = diagnose(mode(), [fd], effects=["sensor_gain"])
    gm = fd.response[0]
    w = 1.0 / SD**2
    gain = float(np.sum(w * (np.conj(g) * gm).real) / np.sum(w * np.abs(g) ** 2))
    var = 1.0 / (2 * np.sum(np.abs(g) ** 2) / SD**2)
    [e] = rep.effects
    assert e["kind"] == "sensor_gain" and e["parameters"]["output"] == "y_t"
    assert e["parameters"]["gain"] == pytest.approx(gain, rel=1e-6)
    c = e["confidence"]["gain"]
    assert c["std"] == pytest.approx(np.sqrt(var), rel=1e-3)
    assert c["ci95_low"] == pytest.approx(gain - 1.96 * np.sqrt(var), rel=1e-6)
    assert c["ci95_high"] == pytest.approx(gain + 1.96 * np.sqrt(var), rel=1e-6)
    chi0 = 2 * np.sum(np.abs(gm - g) ** 2) / SD**2
    chi1 = 2 * np.sum(np.abs(gm - gain * g) ** 2) / SD**2
    assert e["chi_square_improvement"] == pytest.approx(chi0 - chi1, rel=1e-6)
    assert e["n_params"] == 1 and e["realised"] is True and e["equivalent_to"] == []
    assert e["p_value"] == stats.chi2.sf(chi0 - chi1, 1)
    assert e["score"] == pytest.approx(chi0 - chi1 - np.log(2 * OMEGA.size), rel=1e-6)
    assert e["evidence"].startswith("output y_t's row of G_meas is 1.2 times the model's")
    assert f"; chi-square {chi0:.5g} -> {chi1:.5g} (likelihood ratio {chi0 - chi1:.4g} on 1 parameter(s), p = 0, " \
           f"BIC score {chi0 - chi1 - np.log(2 * OMEGA.size):.4g})" in e["evidence"]
    assert "equally well" not in e["evidence"]
    nr1 = np.sqrt(np.sum(np.abs(gm - gain * g) ** 2) / np.sum(np.abs(gm) ** 2))
    assert set(e["error_after"]) == {"nrmse", "fit_percent", "db_rms", "phase_rms_deg"}
    assert e["error_after"]["nrmse"] == pytest.approx(nr1, rel=1e-5)
    # before and after
    assert rep.error_before["nrmse"] == pytest.approx(np.sqrt(np.sum(np.abs(gm - g) ** 2) / np.sum(np.abs(gm) ** 2)),
                                                      rel=1e-10)
    assert rep.error_after["nrmse"] == pytest.approx(nr1, rel=1e-5)
    assert len(rep.error_after["per_channel"]) == 1
    rt = rep.residual_test
    assert rt["chi_square"] == pytest.approx(chi0, rel=1e-10) and rt["dof"] == 2 * OMEGA.size
    assert rt["explained"] is False and rt["p_value"] == 0.0
    ra = rep.residual_test_after
    assert ra["chi_square"] == pytest.approx(chi1, rel=1e-6) and ra["explained"] is True
    assert ra["p_value"] == pytest.approx(stats.chi2.sf(chi1, 2 * OMEGA.size), rel=1e-4)
    assert rep.verdict == "explained: after the effects the residual is noise"
    assert rep.stop_reason == "the residual is noise"
    assert rep.shared_channels == [{"output": "y_t", "input": "w"}] and rep.levels == [None]
    assert rep.notes == [] and rep.rejected == [] and rep.dropped == []
    # the noise figures
    assert rep.noise_source == "std" and rep.noise["source"] == "std"
    nn = np.sqrt(OMEGA.size * SD**2 / np.sum(np.abs(gm) ** 2))
    assert rep.noise_level == pytest.approx(nn, rel=1e-12) and rep.noise["nrmse"] == pytest.approx(nn, rel=1e-12)
    assert rep.noise["sigma_rms"] == pytest.approx(SD, rel=1e-12) and rep.noise["estimate_dof"] is None
    # the impact: b_max of a single mode before, and with the sensor reading `gain` times high after
    im = rep.impact
    assert im["b_max_before"] == pytest.approx(bmax_closed(), rel=1e-6)
    assert im["b_max_after"] == pytest.approx(bmax_closed() / gain, rel=1e-6)
    assert im["chatter_frequency_before_rad_s"] == pytest.approx(WN * np.sqrt(1 + 2 * ZETA), rel=1e-6)
    assert im["chatter_frequency_after_rad_s"] == pytest.approx(WN * np.sqrt(1 + 2 * ZETA), rel=1e-6)
    assert im["b_max_note"] is None and im["b_max_channel"] == {"output": "y_t", "input": "w"}
    assert im["n_states_before"] == 2 and im["n_states_after"] == 2
    assert im["poles_band_rad_s"] == pytest.approx(2 * OMEGA.max())
    p = sorted(im["poles_after"], key=lambda d: d["imag"])
    assert p[1]["real"] == pytest.approx(-ZETA * WN) and p[1]["imag"] == pytest.approx(WN * np.sqrt(1 - ZETA**2))
    assert p[0]["imag"] == pytest.approx(-WN * np.sqrt(1 - ZETA**2))
    assert p[1]["omega_rad_s"] == pytest.approx(WN) and p[1]["zeta"] == pytest.approx(ZETA)
    # the augmented model: the sensor row scaled
    np.testing.assert_allclose(rep.augmented.model.C, [[gain, 0.0]], rtol=1e-6)
    assert rep.units_check["consistent"] is True
    # the report
    d = rep.to_dict(augmented_model_id="abc")
    assert d["augmented_model_id"] == "abc" and "augmented_model" not in d
    assert set(d["augmentation"]) == set(rep.augmented.to_dict()) - {"model"}
    for k in ("noise_level", "noise_source", "verdict", "stop_reason", "levels", "shared_channels"):
        assert d[k] == getattr(rep, k)
    for k in ("noise", "residual_test", "residual_test_after", "error_before", "error_after", "impact",
              "units_check"):
        assert d[k] == getattr(rep, k)
    assert d["effects"] == rep.effects and d["rejected"] == [] and d["dropped"] == [] and d["notes"] == []
    di = rep.to_dict(inline_model=True)
    assert "augmented_model_id" not in di
    np.testing.assert_allclose(di["augmented_model"]["C"], [[gain, 0.0]], rtol=1e-6)
    assert di["augmented_model"] == rep.augmented.model.to_dict()


def test_report_to_dict_copies_and_no_augmented_model() -> None:
    rep = DiagnosisReport(0.1, "std", {"a": 1}, {"b": 2}, {"c": 3}, {"nrmse": 0.5}, [], [], {"nrmse": 0.4}, {},
                          "v", "s", [], [None], notes=["n1"], units_check={"u": 1}, dropped=[{"kind": "x"}])
    d = rep.to_dict()
    assert d["augmented_model_id"] is None and "augmentation" not in d and "augmented_model" not in d
    assert d["notes"] == ["n1"] and d["units_check"] == {"u": 1} and d["dropped"] == [{"kind": "x"}]
    d["notes"].append("x")
    d["noise"]["a"] = 9
    d["residual_test"]["b"] = 9
    d["residual_test_after"]["c"] = 9
    d["units_check"]["u"] = 9
    assert rep.notes == ["n1"] and rep.noise == {"a": 1} and rep.residual_test == {"b": 2}
    assert rep.residual_test_after == {"c": 3} and rep.units_check == {"u": 1}
    di = rep.to_dict(augmented_model_id=7, inline_model=True)
    assert di["augmented_model"] is None and "augmented_model_id" not in di
    bad = DiagnosisReport(float("inf"), "std", {}, {}, {}, {}, [], [], {}, {}, "v", "s", [], [None])
    with pytest.raises(NonFiniteError):
        bad.to_dict()


# --- nothing to find, white noise, units, unexplained, partly explained ----------------------------------

def test_nothing_to_find() -> None:
    rep = diagnose(mode(), [meas(G(), seed=2)], effects=["sensor_gain", "time_delay"])
    assert rep.effects == [] and rep.rejected == [] and rep.dropped == []
    assert rep.verdict == "no effect: the residual is noise" and rep.stop_reason == "the residual is noise"
    assert rep.augmented is None
    assert rep.residual_test["explained"] and rep.residual_test_after == rep.residual_test
    assert rep.error_after == rep.error_before
    assert rep.impact["b_max_after"] == rep.impact["b_max_before"] == pytest.approx(bmax_closed(), rel=1e-6)
    assert rep.impact["poles_after"] == rep.impact["poles_before"]
    assert rep.notes == []


def test_white_but_larger_than_the_stated_noise() -> None:
    rep = diagnose(mode(), [meas(G(), seed=3, mult=4.0)], effects=["sensor_gain"])
    assert rep.effects == []
    assert rep.stop_reason == "the residual is white (no structure to explain) but larger than the stated noise"
    stat = rep.residual_test["statistic"]
    assert rep.verdict == (f"no effect: the residual is white, so there is nothing systematic to explain, but "
                           f"{np.sqrt(stat):.3g} times the stated noise; the noise level (std or coherence) "
                           "is understated, or the data are not from this system")
    assert np.sqrt(stat) == pytest.approx(4.0, rel=0.15)


def test_units_mismatch_stops_the_search() -> None:
    # a measurement in mm declared in metres: a pure factor 1000
    rep = diagnose(mode(), [meas(1000.0 * G(), seed=4, sd=10.0)], effects=["sensor_gain"])
    assert rep.units_check["consistent"] is False and rep.effects == []
    assert rep.stop_reason == "units mismatch: no effect is searched for until the units agree"
    assert rep.verdict == rep.units_check["message"]


def test_unexplained_partly_explained_and_explained_up_to_white_noise() -> None:
    g = G()
    # a gain the allowed kinds cannot explain
    rep = diagnose(mode(), [meas(1.2 * g, seed=5)], effects=["time_delay"])
    assert rep.effects == [] and rep.augmented is None
    assert rep.verdict == "unexplained: the residual is more than noise but no candidate effect explains it"
    assert rep.stop_reason == "no significant, plausible candidate left" and len(rep.rejected) == 1
    # a gain and a lag, one effect allowed
    gl = 1.2 * g / (1 + 1j * OMEGA / 300.0)
    rep2 = diagnose(mode(), [meas(gl, seed=6)], effects=["sensor_gain", "actuator_lag"], max_effects=1)
    assert len(rep2.effects) == 1 and rep2.stop_reason == "max_effects reached"
    assert rep2.verdict == ("partly explained: the effects found improve the model but the residual is still more "
                            "than noise")
    gd = 1.2 * g * np.exp(-1j * OMEGA * 2e-3)
    fd3 = meas(gd, seed=6)
    rep3 = diagnose(mode(), [fd3], effects=["sensor_gain", "time_delay"], pade_order=3)
    assert sorted(e["kind"] for e in rep3.effects) == ["sensor_gain", "time_delay"]
    # each effect's error is that of the model with the effects up to it
    e0, e1 = rep3.effects
    gm3 = fd3.response[0]
    if e0["kind"] == "sensor_gain":
        g_first = e0["parameters"]["gain"] * g
    else:
        g_first = g * np.exp(-1j * OMEGA * e0["parameters"]["tau_s"])
    nr = np.sqrt(np.sum(np.abs(gm3 - g_first) ** 2) / np.sum(np.abs(gm3) ** 2))
    assert e0["error_after"]["nrmse"] == pytest.approx(nr, rel=1e-3) and e0["error_after"]["nrmse"] > 2 * \
        e1["error_after"]["nrmse"]
    assert rep3.augmented.to_dict()["pade_order"] == 3 and rep3.augmented.model.n_states == 2 + 3
    assert rep3.verdict == "explained: after the effects the residual is noise"
    tau = [e for e in rep3.effects if e["kind"] == "time_delay"][0]["parameters"]["tau_s"]
    assert tau == pytest.approx(2e-3, rel=0.01)
    assert rep3.augmented.to_dict()["input_delays_s"] != {}
    # a gain with noise four times the stated level: after the gain the residual is white but large
    rep4 = diagnose(mode(), [meas(1.5 * g, seed=7, mult=4.0)], effects=["sensor_gain"])
    assert len(rep4.effects) == 1
    assert rep4.verdict == ("explained up to white noise: after the effects the residual has no structure left, "
                            "but it is larger than the stated noise level")


def test_estimated_noise_scales_the_confidence() -> None:
    g = G()
    fd = meas(1.2 * g, seed=8, std=False)
    rep = diagnose(mode(), [fd], effects=["sensor_gain"])
    assert rep.noise_source == "estimated"
    assert rep.noise["estimate_dof"] == float(OMEGA.size - 2)
    [e] = rep.effects
    from app.engine.diagnose.residual import build_shared, roughness_sigma

    sh = build_shared(mode(), [fd])
    gain = e["parameters"]["gain"]
    R1 = sh.Gm - gain * sh.G0
    var = 1.0 / (2 * np.sum(np.abs(sh.G0 / sh.sigma) ** 2))
    sig1, _ = roughness_sigma(R1, sh.omega_rad_s, sh.segments, sh.extra["sigma_floor"])
    chi1 = 2 * np.sum(np.abs(R1 / sig1) ** 2)
    scale = max(1.0, chi1 / (2 * sh.n - 1))
    assert rep.residual_test_after["chi_square"] == pytest.approx(chi1, rel=1e-6)
    assert e["confidence"]["gain"]["std"] == pytest.approx(np.sqrt(var * scale), rel=2e-3)
    assert e["parameters"]["gain"] == pytest.approx(1.2, rel=0.01)


def test_notes_for_parameter_error_without_a_rig() -> None:
    fd = meas(1.2 * G(), seed=9)
    rep = diagnose(mode(), [fd], effects=["parameter_error", "sensor_gain"])
    assert rep.notes == ["parameter_error needs the rig the model was built from; it was not tried"]
    assert dg.effects_requested_physical(["parameter_error"]) is True
    assert dg.effects_requested_physical(list(dg.ALL_KINDS)) is False
    assert dg.effects_requested_physical(tuple(dg.ALL_KINDS)) is False
    rep2 = diagnose(mode(), [fd], effects=["sensor_gain"])
    assert rep2.notes == []


def test_all_kinds_on_a_sensor_gain() -> None:
    # every kind allowed (the modal kinds get the model's modal data): the sensor gain is found (as the
    # equivalent input gain, first in the tie order), no note about the rig
    fd = meas(1.2 * G(), seed=10)
    rep = diagnose(mode(), [fd])
    assert rep.notes == []
    assert [e["kind"] for e in rep.effects] == ["input_gain"]
    assert rep.effects[0]["equivalent_to"] == ["sensor_gain(output=y_t)"]
    assert "; the data explain it equally well as sensor_gain(output=y_t)" in rep.effects[0]["evidence"]
    assert rep.effects[0]["evidence"].startswith("input w's column of G_meas is ")
    assert rep.verdict == "explained: after the effects the residual is noise"


def test_a_level_dependent_mode_is_reported_not_realised() -> None:
    om = np.geomspace(60.0, 160.0, 80)
    fds = [meas(G(om, wn=98.0), seed=11, level=1.0, omega=om), meas(G(om, wn=102.0), seed=12, level=2.0, omega=om)]
    rep = diagnose(mode(), fds, effects=["nonlinearity"])
    assert [e["kind"] for e in rep.effects] == ["nonlinearity"]
    assert rep.effects[0]["realised"] is False
    assert rep.augmented is None and rep.levels == [1.0, 2.0]
    assert ("a level-dependent mode has no linear realisation: the augmented model leaves it out; "
            "use the per-level parameters to bracket b_max") in rep.notes
    assert rep.impact["n_states_after"] == 2


# --- impact and poles -----------------------------------------------------------------------------------

def test_poles_in_band_closed_form() -> None:
    A = np.zeros((4, 4))
    A[0, 1] = A[2, 3] = 1.0
    A[1, :2] = [-100.0**2, -2 * 0.05 * 100.0]
    A[3, 2:] = [-2000.0**2, -2 * 0.1 * 2000.0]
    sys = StateSpace.from_arrays(A, [[0], [1], [0], [1]], [[1.0, 0, 1.0, 0]])
    assert len(dg.poles_in_band(sys, 999.0)) == 2
    assert len(dg.poles_in_band(sys, 1000.0 * (1 + 1e-12))) == 4
    rows = dg.poles_in_band(sys, 500.0)
    want = -0.05 * 100 + 1j * 100 * np.sqrt(1 - 0.05**2)
    assert sorted(r["imag"] for r in rows) == pytest.approx([-want.imag, want.imag])
    for r in rows:
        assert r["real"] == pytest.approx(want.real) and r["omega_rad_s"] == pytest.approx(100.0)
        assert r["zeta"] == pytest.approx(0.05)
        assert all(isinstance(v, float) for v in r.values())
    assert dg.poles_in_band(sys, 1.0) == []
    from app.engine.core.statespace import natural_frequency_damping

    wn_hi = float(natural_frequency_damping(sys.poles())[0].max())
    assert len(dg.poles_in_band(sys, wn_hi / 2.0)) == 4  # a pole exactly at twice the band is in


def test_impact_notes() -> None:
    from app.engine.diagnose.residual import build_shared

    sh = build_shared(mode(), [meas(G(), seed=13)])
    # no such channel
    im = dg._impact(mode(), None, sh, "y_x", "w")
    assert im["b_max_before"] is None and im["b_max_after"] is None
    assert im["b_max_note"] == "b_max_before: the model has no y_x/w channel; b_max_after: the model has no y_x/w channel"
    assert dg._impact(mode(), None, sh, "y_t", "q")["b_max_note"].startswith("b_max_before: the model has no y_t/q")
    # unstable
    bad = StateSpace.from_arrays([[0, 1], [-WN**2, 2 * ZETA * WN]], [[0], [WN**2]], [[1.0, 0]], inputs=["w"],
                                 outputs=["y_t"])
    imb = dg._impact(bad, None, sh, "y_t", "w")
    p = complex(ZETA * WN, WN * np.sqrt(1 - ZETA**2))
    assert imb["b_max_before"] is None
    assert imb["b_max_note"].startswith("b_max_before: b_max needs a stable model; poles ")
    assert imb["b_max_note"].count("are unstable") == 2
    pl = [complex(x) for x in bad.poles() if x.real >= 0][:2]
    one = f"b_max needs a stable model; poles {pl[0]:.4g}, {pl[1]:.4g} are unstable"
    assert imb["b_max_note"] == f"b_max_before: {one}; b_max_after: {one}"
    assert abs(pl[0] - p) < 1e-6 * WN or abs(pl[0] - p.conjugate()) < 1e-6 * WN
    # undamped (Re = 0 exactly) poles are unstable too, and at most two are named
    und = StateSpace.from_arrays([[0, 1], [-WN**2, 0.0]], [[0], [WN**2]], [[1.0, 0]], inputs=["w"], outputs=["y_t"])
    imu = dg._impact(und, None, sh, "y_t", "w")
    pu = [complex(x) for x in und.poles()]
    assert all(x.real == 0 for x in pu)
    assert imu["b_max_note"].startswith(f"b_max_before: b_max needs a stable model; poles {pu[0]:.4g}, {pu[1]:.4g} are")
    A4 = np.zeros((4, 4))
    A4[0, 1] = A4[2, 3] = 1.0
    A4[1, :2] = [-WN**2, 5.0]
    A4[3, 2:] = [-(3 * WN) ** 2, 7.0]
    four = StateSpace.from_arrays(A4, [[0], [1], [0], [1]], [[1.0, 0, 1.0, 0]], inputs=["w"], outputs=["y_t"])
    im4 = dg._impact(four, None, sh, "y_t", "w")
    first = im4["b_max_note"].split("; b_max_after")[0]
    assert first.count(", ") == 1 and first.endswith("are unstable")
    # no chatter limit (Re G never negative): the engine's reason
    lag = StateSpace.from_arrays([[-10.0]], [[10.0]], [[1.0]], inputs=["w"], outputs=["y_t"])
    iml = dg._impact(lag, None, sh, "y_t", "w")
    assert iml["b_max_before"] is None and iml["b_max_note"].startswith("b_max_before: Re G of y_t/w is never negative")
    assert "b_max_after: Re G" in iml["b_max_note"]
    assert iml["poles_before"] == [] or iml["poles_before"][0]["omega_rad_s"] == pytest.approx(10.0)
    assert iml["n_states_before"] == 1


def test_summary_and_nullable_confidence() -> None:
    fig = {"nrmse": 0.1, "fit_percent": 90.0, "db_rms": 1.0, "phase_rms_deg": 2.0, "per_channel": []}
    assert dg._summary(fig) == {"nrmse": 0.1, "fit_percent": 90.0, "db_rms": 1.0, "phase_rms_deg": 2.0}
    conf = {"gain": {"std": float("inf"), "ci95_low": 1.0, "ci95_high": float("nan")}, "note": "x", "n": 3}
    assert dg._nullable_confidence(conf) == {"gain": {"std": None, "ci95_low": 1.0, "ci95_high": None},
                                             "note": "x", "n": 3}


def test_an_unmodelled_mode_on_the_models_own_mode_is_refused_whatever_else_is_allowed() -> None:
    # the model's mode moved from 100 to 104 rad/s: a misfit of that mode, not a mode the model lacks,
    # also when unmodeled_mode is the only kind asked for (the guard needs the model's modes)
    om = np.geomspace(30.0, 300.0, 150)
    fd = meas(G(om, wn=104.0), seed=21, omega=om)
    rep = diagnose(mode(), [fd], effects=["unmodeled_mode"])
    assert rep.effects == []
    near = [r for r in rep.rejected if r["kind"] == "unmodeled_mode"
            and abs(r["parameters"]["omega_rad_s"] - 100.0) <= 0.1 * 100.0]
    assert near and all(r["reason"].startswith("the model has a mode there (mode 0 at 100 rad/s") for r in near)
    assert rep.verdict == "unexplained: the residual is more than noise but no candidate effect explains it"


def test_each_modal_kind_gets_the_models_modes() -> None:
    om = np.geomspace(30.0, 300.0, 150)
    fd = meas(G(om, wn=104.0), seed=22, omega=om)
    for kinds in (["mode_shift"], ["mode_participation"], ["mode_shift", "nonlinearity", "mode_participation"],
                  ["mode_shift", "nonlinearity", "mode_participation", "unmodeled_mode"]):
        rep = diagnose(mode(), [fd], effects=kinds)
        assert len(rep.effects) == 1 and rep.effects[0]["kind"] in ("mode_shift", "mode_participation"), kinds
        assert rep.effects[0]["parameters"]["omega_rad_s"] == pytest.approx(104.0, rel=2e-3)


def test_alpha_reaches_both_residual_tests_and_the_search() -> None:
    from app.engine.diagnose.residual import build_shared, residual_test

    g = G()
    for seed in range(100, 140):
        fd = meas(1.2 * g, seed=seed)
        sh = build_shared(mode(), [fd])
        gain = float(np.sum((np.conj(sh.G0) * sh.Gm).real) / np.sum(np.abs(sh.G0) ** 2))
        t1 = residual_test(sh.Gm - gain * sh.G0, sh)
        a = 1.001 * min(t1.p_value, t1.whiteness_p_value)
        if 0.02 < a < 0.4:
            break
    assert 0.02 < a < 0.4
    rep2 = diagnose(mode(), [fd], effects=["sensor_gain"], alpha=a)
    assert rep2.residual_test["alpha"] == a and rep2.residual_test_after["alpha"] == a
    # the search is told too: after the gain the residual is not noise at that level, and nothing is left
    assert rep2.stop_reason == "no candidate effect left"
    assert rep2.verdict.startswith(("partly explained", "explained up to white noise"))
    # nothing to find at 0.01, but at an alpha above the residual's p-value the test fails
    fd0 = meas(g, seed=2)
    t0 = residual_test(fd0.response[0] - g, build_shared(mode(), [fd0]))
    rep3 = diagnose(mode(), [fd0], effects=["sensor_gain"], alpha=1.001 * min(t0.p_value, t0.whiteness_p_value))
    assert rep3.residual_test["explained"] is False and rep3.verdict != "no effect: the residual is noise"


def test_coherence_with_the_number_of_averages() -> None:
    g = G()
    rng = np.random.default_rng(23)
    coh = np.full((1, OMEGA.size), 0.95)
    sig = np.abs(1.2 * g) * np.sqrt((1 - 0.95) / 0.95 / 16)
    gm = 1.2 * g + sig / np.sqrt(2) * (rng.standard_normal(g.size) + 1j * rng.standard_normal(g.size))
    fd = FrequencyData(OMEGA, (("y_t", "w"),), gm[None, :], coherence=coh)
    rep = diagnose(mode(), [fd], effects=["sensor_gain"], n_averages=16)
    assert rep.noise_source == "coherence" and rep.noise["estimate_dof"] is None
    want = np.sqrt(np.mean(np.abs(gm) ** 2 * (1 - 0.95) / 0.95 / 16))
    assert rep.noise["sigma_rms"] == pytest.approx(want, rel=1e-9)
    assert diagnose(mode(), [fd], effects=["sensor_gain"]).noise_source == "estimated"


def test_estimated_noise_with_structure_left_inflates_the_confidence() -> None:
    # a gain and a small delay, only the gain allowed: the smooth leftover is not in the roughness
    # estimate, so the reduced chi-square after the gain exceeds 1 and scales the covariance
    from app.engine.diagnose.residual import build_shared, roughness_sigma

    g = G()
    fd = meas(1.2 * g * np.exp(-1j * OMEGA * 2e-4), seed=24, std=False)
    rep = diagnose(mode(), [fd], effects=["sensor_gain"])
    [e] = rep.effects
    sh = build_shared(mode(), [fd])
    gain = e["parameters"]["gain"]
    R1 = sh.Gm - gain * sh.G0
    sig1, _ = roughness_sigma(R1, sh.omega_rad_s, sh.segments, sh.extra["sigma_floor"])
    chi1 = 2 * np.sum(np.abs(R1 / sig1) ** 2)
    scale = chi1 / (2 * sh.n - 1)
    assert scale > 2.0
    var = 1.0 / (2 * np.sum(np.abs(sh.G0 / sh.sigma) ** 2))
    assert e["confidence"]["gain"]["std"] == pytest.approx(np.sqrt(var * scale), rel=1e-4)


def test_a_rig_that_did_not_build_the_model() -> None:
    from app.engine.structure.rig import load_preset

    fd = meas(1.2 * G(), seed=25)
    rig = load_preset("seed-rig")
    rep = diagnose(mode(), [fd], effects=["parameter_error", "sensor_gain"], rig=rig)
    assert rep.notes == ["the model is not the rig's FE build; parameter_error was not tried"]
    assert [e["kind"] for e in rep.effects] == ["sensor_gain"]
    # parameter_error not asked for: the rig is not looked at
    rep2 = diagnose(mode(), [fd], effects=["sensor_gain"], rig=rig)
    assert rep2.notes == []


def test_impact_on_a_named_channel() -> None:
    from app.engine.diagnose.residual import build_shared

    m = mode(out="y", inp="f")
    sh = build_shared(m, [meas(G(), seed=26, out="y", inp="f")])
    im = dg._impact(m, None, sh, "y", "f")
    assert im["b_max_before"] == pytest.approx(bmax_closed(), rel=1e-6) and im["b_max_note"] is None
    assert im["b_max_channel"] == {"output": "y", "input": "f"}
    rep = diagnose(m, [meas(1.2 * G(), seed=26, out="y", inp="f")], effects=["sensor_gain"], b_max_output="y",
                   b_max_input="f")
    assert rep.impact["b_max_after"] == pytest.approx(bmax_closed() / rep.effects[0]["parameters"]["gain"], rel=1e-6)
