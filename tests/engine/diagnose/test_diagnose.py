"""Diagnosis on measured data with undeclared effects (issue 6).

Every measurement here is made by tests/engine/diagnose/diagnose_cases.py from a known model
with a known effect (computed with python-control and the effect's own transfer
function, not with the diagnosis code) plus complex Gaussian noise; the diagnosis is
not told what was done and must name it: the kind, the input/output/mode, the
parameter within a stated tolerance, and an error afterwards at the noise floor.
"""

from __future__ import annotations

import numpy as np
import pytest

from app.engine.core.errors import InvalidParameterError, UnknownChannelError
from app.engine.core.fdata import FrequencyData
from app.engine.core.statespace import StateSpace
from app.engine.diagnose import diagnose
from app.engine.stability.bmax import b_max
from tests.engine.diagnose.diagnose_cases import (
    CHANNELS,
    OMEGA,
    add_mode,
    channel_matrix,
    eq520,
    measurement,
    noisy,
    response_control,
    shifted_mode_response,
)

W = OMEGA
S = 1j * OMEGA


@pytest.fixture(scope="module")
def model() -> StateSpace:
    return eq520()


@pytest.fixture(scope="module")
def G(model: StateSpace) -> np.ndarray:
    return channel_matrix(model, W)


def floor_nrmse(fd: FrequencyData, G_true: np.ndarray) -> float:
    """NRMSE of the truth against the noisy data: what a perfect model would score."""
    return float(np.sqrt(np.sum(np.abs(fd.response - G_true) ** 2) / np.sum(np.abs(fd.response) ** 2)))


def col(name: str) -> list[int]:
    return [k for k, (_, i) in enumerate(CHANNELS) if i == name]


def row(name: str) -> list[int]:
    return [k for k, (o, _) in enumerate(CHANNELS) if o == name]


def single(model, G_true, seed=7, with_std=True, **kw):
    fd = measurement(G_true, seed, with_std)
    rep = diagnose(model, [fd], **kw)
    d = rep.to_dict()
    assert d["residual_test"]["explained"] is False
    assert d["residual_test"]["p_value"] < 1e-6
    # the error afterwards is at the noise floor a perfect model would reach
    assert d["error_after"]["nrmse"] <= 1.03 * floor_nrmse(fd, G_true)
    assert d["residual_test_after"]["explained"] is True
    assert d["error_before"]["nrmse"] > 2.0 * d["error_after"]["nrmse"]
    return d, rep, fd


def only(d: dict, kind: str) -> dict:
    kinds = [e["kind"] for e in d["effects"]]
    assert kinds == [kind], f"expected only {kind}, got {kinds}: {[e['evidence'] for e in d['effects']]}"
    return d["effects"][0]


# ------------------------------------------------------------------ one effect at a time


@pytest.mark.parametrize("with_std", [True, False])
def test_time_delay_on_all_channels(model, G, with_std):
    tau = 0.8e-3
    d, rep, _ = single(model, G * np.exp(-S * tau), with_std=with_std)
    e = only(d, "time_delay")
    assert e["parameters"]["input"] == "all"
    np.testing.assert_allclose(e["parameters"]["tau_s"], tau, rtol=0.01)
    assert d["noise_source"] == ("std" if with_std else "estimated")
    # the augmented model keeps the exact delay and a 4-state Pade realisation
    aug = rep.augmented
    assert aug is not None and aug.model.n_states == 4 + 2 * 4
    assert set(aug.input_delays_s) == {"u", "w"}
    g_pade = response_control(aug.model, W)
    truth = G * np.exp(-S * tau)
    for k, (o, i) in enumerate(CHANNELS):
        gp = g_pade[aug.model.outputs.index(o), aug.model.inputs.index(i)]
        err = np.sqrt(np.sum(np.abs(gp - truth[k]) ** 2) / np.sum(np.abs(truth[k]) ** 2))
        assert err < 0.05  # the Pade phase error is reported: 4th order at omega tau <= 2.4
    assert d["augmentation"]["pade_max_phase_error_deg"] < 5.0


def test_time_delay_on_one_input(model, G):
    tau = 0.6e-3
    Gt = G.copy()
    Gt[col("w")] *= np.exp(-S * tau)
    d, _, _ = single(model, Gt)
    e = only(d, "time_delay")
    assert e["parameters"]["input"] == "w"
    np.testing.assert_allclose(e["parameters"]["tau_s"], tau, rtol=0.01)
    sd = e["confidence"]["tau_s"]["std"]
    assert abs(e["parameters"]["tau_s"] - tau) < 4 * sd


def test_actuator_lag(model, G):
    wb = 900.0
    Gt = G.copy()
    Gt[col("u")] *= 1.0 / (1.0 + S / wb)
    d, rep, _ = single(model, Gt)
    e = only(d, "actuator_lag")
    assert e["parameters"]["input"] == "u"
    np.testing.assert_allclose(e["parameters"]["bandwidth_rad_s"], wb, rtol=0.03)
    # one extra state whose pole is -omega_b
    poles = rep.augmented.model.poles()
    assert rep.augmented.model.n_states == 5
    assert np.min(np.abs(poles + e["parameters"]["bandwidth_rad_s"])) < 1e-6 * wb


def test_sensor_lag(model, G):
    wb = 1200.0
    Gt = G.copy()
    Gt[row("y_t")] *= 1.0 / (1.0 + S / wb)
    d, _, _ = single(model, Gt)
    e = only(d, "sensor_lag")
    assert e["parameters"]["output"] == "y_t"
    np.testing.assert_allclose(e["parameters"]["bandwidth_rad_s"], wb, rtol=0.03)


def test_input_gain(model, G):
    Gt = G.copy()
    Gt[col("w")] *= 0.9
    d, _, _ = single(model, Gt)
    e = only(d, "input_gain")
    assert e["parameters"]["input"] == "w"
    np.testing.assert_allclose(e["parameters"]["gain"], 0.9, rtol=0.005)
    assert abs(e["parameters"]["gain"] - 0.9) < 4 * e["confidence"]["gain"]["std"]


@pytest.mark.parametrize("with_std", [True, False])
def test_sensor_gain(model, G, with_std):
    Gt = G.copy()
    Gt[row("y_t")] *= 1.08
    d, _, _ = single(model, Gt, with_std=with_std)
    e = only(d, "sensor_gain")
    assert e["parameters"]["output"] == "y_t"
    np.testing.assert_allclose(e["parameters"]["gain"], 1.08, rtol=0.005)


def test_unmodeled_mode(model):
    w_m, z_m = 1500.0, 0.02
    truth = add_mode(model, w_m, z_m, b=np.array([2e4, 6e4]), c=np.array([0.3, 1.0, 0.0, 0.0]))
    Gt = channel_matrix(truth, W)
    d, rep, _ = single(model, Gt)
    e = only(d, "unmodeled_mode")
    np.testing.assert_allclose(e["parameters"]["omega_rad_s"], w_m, rtol=0.005)
    np.testing.assert_allclose(e["parameters"]["zeta"], z_m, rtol=0.1)
    # a mode is two states, and the augmented model has the new pole
    assert rep.augmented.model.n_states == 6
    lam = complex(-z_m * w_m, w_m * np.sqrt(1 - z_m**2))
    assert np.min(np.abs(rep.augmented.model.poles() - lam)) < 0.01 * w_m
    # the residues are rank one and match the physical mode's: c_o b_i / (2 j omega_d)
    res = {(r["output"], r["input"]): complex(r["real"], r["imag"]) for r in e["parameters"]["residues"]}
    wd = w_m * np.sqrt(1 - z_m**2)
    expect = 1.0 * 6e4 / (2j * wd)  # y_t / w
    assert abs(res[("y_t", "w")] - expect) < 0.05 * abs(expect)


@pytest.mark.parametrize("mode_index,w_new,z_new", [(1, 530.0, 0.015), (0, 190.0, 0.2)])
def test_mode_shift(model, mode_index, w_new, z_new):
    Gt = shifted_mode_response(model, mode_index, w_new, z_new)
    d, rep, _ = single(model, Gt)
    e = only(d, "mode_shift")
    assert e["parameters"]["mode_index"] == mode_index
    np.testing.assert_allclose(e["parameters"]["omega_rad_s"], w_new, rtol=0.002)
    np.testing.assert_allclose(e["parameters"]["zeta"], z_new, rtol=0.05)
    # the augmented model's poles moved, the others stayed
    after = rep.augmented.model.poles()
    lam = complex(-z_new * w_new, w_new * np.sqrt(1 - z_new**2))
    assert np.min(np.abs(after - lam)) < 0.005 * w_new
    other = [p for p in model.poles() if p.imag > 0 and abs(abs(p) - e["parameters"]["omega_model_rad_s"]) > 1]
    for p in other:
        assert np.min(np.abs(after - p)) < 1e-6 * abs(p)
    assert d["impact"]["b_max_after"] != d["impact"]["b_max_before"]
    # b_max after is the stability limit of the augmented model (g_yt,w, eq. 5.15) ...
    assert d["impact"]["b_max_channel"] == {"output": "y_t", "input": "w"}
    np.testing.assert_allclose(d["impact"]["b_max_after"], b_max(rep.augmented.model).b_max, rtol=1e-9)
    # ... and, independently, close to -1 / (2 min Re g_yt,w) of the true shifted system that
    # generated the data (its modal sum around python-control, on a 0.05 rad/s grid). The fit
    # recovers omega to 0.2 % and zeta to 5 %; b_max follows to 0.15 % here, so 0.5 %.
    om = np.arange(1.0, 2 * W.max(), 0.05)
    g_true = shifted_mode_response(model, mode_index, w_new, z_new, omega=om, channels=[("y_t", "w")])[0]
    g_model = channel_matrix(model, om, channels=[("y_t", "w")])[0]
    np.testing.assert_allclose(d["impact"]["b_max_after"], -1 / (2 * g_true.real.min()), rtol=5e-3)
    # the model before, exactly (the 0.05 rad/s grid misses the true minimum by ~2.5e-6)
    np.testing.assert_allclose(d["impact"]["b_max_before"], -1 / (2 * g_model.real.min()), rtol=2e-5)


# ------------------------------------------------------------------ several effects


def test_two_effects_mode_and_delay(model):
    tau = 0.5e-3
    truth = add_mode(model, 1500.0, 0.02, b=np.array([0.0, 6e4]), c=np.array([0.0, 1.0, 0.0, 0.0]))
    Gt = channel_matrix(truth, W) * np.exp(-S * tau)
    d, rep, _ = single(model, Gt)
    kinds = sorted(e["kind"] for e in d["effects"])
    assert kinds == ["time_delay", "unmodeled_mode"]
    by = {e["kind"]: e for e in d["effects"]}
    assert by["time_delay"]["parameters"]["input"] == "all"
    np.testing.assert_allclose(by["time_delay"]["parameters"]["tau_s"], tau, rtol=0.02)
    np.testing.assert_allclose(by["unmodeled_mode"]["parameters"]["omega_rad_s"], 1500.0, rtol=0.005)
    # each effect reports the error after it, falling to the final one
    errs = [e["error_after"]["nrmse"] for e in d["effects"]]
    assert errs[0] < d["error_before"]["nrmse"] and errs[-1] <= errs[0]
    assert rep.augmented.model.n_states == 4 + 2 + 2 * 4


def test_two_effects_lag_and_gain(model, G):
    Gt = G.copy()
    Gt[col("u")] *= 1.0 / (1.0 + S / 700.0)
    Gt[row("y_a")] *= 0.92
    d, _, _ = single(model, Gt)
    by = {e["kind"]: e for e in d["effects"]}
    assert sorted(by) == ["actuator_lag", "sensor_gain"]
    assert by["actuator_lag"]["parameters"]["input"] == "u"
    assert by["sensor_gain"]["parameters"]["output"] == "y_a"
    np.testing.assert_allclose(by["actuator_lag"]["parameters"]["bandwidth_rad_s"], 700.0, rtol=0.03)
    np.testing.assert_allclose(by["sensor_gain"]["parameters"]["gain"], 0.92, rtol=0.005)


# ------------------------------------------------------------------ excitation levels


def test_level_dependent_mode_is_reported_as_nonlinearity(model):
    levels = [(1.0, 542.3), (2.0, 536.0), (4.0, 524.0)]  # softening with level
    fds = [measurement(shifted_mode_response(model, 1, w_, 0.0107), 20 + k, level=lv)
           for k, (lv, w_) in enumerate(levels)]
    d = diagnose(model, fds).to_dict()
    e = only(d, "nonlinearity")
    p = e["parameters"]
    assert p["mode_index"] == 1 and p["quantity"] == "omega_rad_s" and p["trend"] == "decreasing"
    got = [x["omega_rad_s"] for x in p["per_level"]]
    np.testing.assert_allclose(got, [w_ for _, w_ in levels], rtol=0.002)
    assert [x["excitation_level"] for x in p["per_level"]] == [1.0, 2.0, 4.0]
    # the trend is significant: its 95 % interval excludes zero and holds the true slope
    slope = e["confidence"]["slope_per_unit_level"]
    assert slope["ci95_high"] < 0
    true_slope = np.polyfit([1.0, 2.0, 4.0], [w_ for _, w_ in levels], 1)[0]
    assert abs(p["slope_per_unit_level"] - true_slope) < 4 * slope["std"] + 0.05
    # a level dependence is not forced into a linear effect, and has no linear realisation
    assert d["augmented_model_id"] is None and "augmentation" not in d
    assert any(r["kind"] == "mode_shift" for r in d["rejected"])


def test_same_shift_at_every_level_is_linear(model):
    fds = [measurement(shifted_mode_response(model, 1, 530.0, 0.0107), 30 + k, level=lv)
           for k, lv in enumerate([1.0, 2.0, 4.0])]
    d = diagnose(model, fds).to_dict()
    e = only(d, "mode_shift")
    np.testing.assert_allclose(e["parameters"]["omega_rad_s"], 530.0, rtol=0.002)
    nl = [r for r in d["rejected"] if r["kind"] == "nonlinearity"]
    assert nl and all("not significant" in r["reason"] or "smaller score" in r["reason"] for r in nl)


# ------------------------------------------------------------------ channels, units, requests


def test_units_are_converted(model, G):
    # the same noise-only data expressed in mm/N: the model (in m) must be scaled by 1000
    fd = measurement(G, 3)
    mm = FrequencyData(fd.omega_rad_s, fd.channels, fd.response * 1e3, std=fd.std * 1e3,
                       units={"length": "mm"})
    d = diagnose(model, [mm]).to_dict()
    assert d["effects"] == [] and d["residual_test"]["explained"] is True
    np.testing.assert_allclose(d["error_before"]["nrmse"], floor_nrmse(fd, G), rtol=1e-9)


def test_only_shared_channels_are_compared(model, G):
    fd = measurement(G, 3)
    extra = FrequencyData(fd.omega_rad_s, fd.channels + (("y_z", "u"),),
                          np.vstack([fd.response, fd.response[:1] * 5]), std=np.vstack([fd.std, fd.std[:1]]))
    d = diagnose(model, [extra]).to_dict()
    assert len(d["shared_channels"]) == 4 and d["effects"] == []


def test_no_shared_channel_is_refused(model):
    fd = FrequencyData(W, (("z", "q"),), np.ones((1, W.size), dtype=complex))
    with pytest.raises(UnknownChannelError) as exc:
        diagnose(model, [fd])
    assert exc.value.field == "measurement_id"


@pytest.mark.parametrize("kw,field", [
    ({"effects": ["time_delay", "gremlins"]}, "effects"),
    ({"effects": []}, "effects"),
    ({"max_effects": 0}, "max_effects"),
    ({"max_effects": 99}, "max_effects"),
])
def test_bad_requests_name_the_field(model, G, kw, field):
    with pytest.raises(InvalidParameterError) as exc:
        diagnose(model, [measurement(G, 1)], **kw)
    assert exc.value.field == field


def test_allowed_kinds_restrict_the_search(model, G):
    Gt = G * np.exp(-S * 0.8e-3)
    d = diagnose(model, [measurement(Gt, 2)], effects=["sensor_gain", "input_gain"]).to_dict()
    # a delay cannot be explained by gains: the report says so instead of inventing one
    assert all(e["kind"] in ("sensor_gain", "input_gain") for e in d["effects"])
    assert d["residual_test_after"]["explained"] is False
    assert d["verdict"].startswith(("unexplained", "partly"))


def test_unstable_model_reports_impact_null_with_reason(model, G):
    A = np.array(model.A) + 40.0 * np.eye(4)  # every pole moved right: unstable
    bad = StateSpace.from_arrays(A, model.B, model.C, inputs=model.inputs, outputs=model.outputs)
    d = diagnose(bad, [measurement(G, 1)], max_effects=1).to_dict()
    assert d["impact"]["b_max_before"] is None
    assert "stable" in d["impact"]["b_max_note"]


def test_report_contract(model, G):
    Gt = G.copy()
    Gt[row("y_t")] *= 1.08
    d = diagnose(model, [measurement(Gt, 5)]).to_dict()
    for key in ("noise_level", "residual_test", "error_before", "effects", "rejected", "error_after",
                "augmented_model_id", "impact"):
        assert key in d
    assert set(d["residual_test"]) >= {"statistic", "p_value", "whiteness_p_value", "explained"}
    for fig in (d["error_before"], d["error_after"]):
        assert set(fig) >= {"nrmse", "db_rms", "phase_rms_deg", "per_channel"}
        assert len(fig["per_channel"]) == 4
    e = d["effects"][0]
    assert set(e) >= {"kind", "parameters", "confidence", "evidence", "error_after"}
    assert "nrmse" in e["error_after"]
    for r in d["rejected"]:
        assert set(r) >= {"kind", "parameters", "score"}
        assert r["reason"]
    assert set(d["impact"]) >= {"b_max_before", "b_max_after", "poles_before", "poles_after"}
    inline = diagnose(model, [measurement(Gt, 5)]).to_dict(inline_model=True)
    assert "augmented_model_id" not in inline
    StateSpace.from_dict(inline["augmented_model"])  # a valid model body


def test_noise_from_coherence_and_averages(model, G):
    n_avg = 20
    gamma2 = np.full(G.shape, 0.98)
    sigma = np.abs(G) * np.sqrt((1 - gamma2) / (gamma2 * n_avg))  # Bendat and Piersol, ch. 9
    rng = np.random.default_rng(8)
    noise = sigma / np.sqrt(2) * (rng.standard_normal(G.shape) + 1j * rng.standard_normal(G.shape))
    quiet = FrequencyData(W, CHANNELS, G + noise, coherence=gamma2)
    d = diagnose(model, [quiet], n_averages=n_avg).to_dict()
    assert d["noise_source"] == "coherence" and d["effects"] == []
    # the level the data state: from the measured |G| (the truth is unknown to the tool)
    s_meas = np.abs(G + noise) * np.sqrt((1 - gamma2) / (gamma2 * n_avg))
    np.testing.assert_allclose(d["noise_level"], float(np.sqrt(np.sum(s_meas**2) / np.sum(np.abs(G + noise) ** 2))),
                               rtol=1e-9)
    Gt = G.copy()
    Gt[row("y_a")] *= 1.1
    loud = FrequencyData(W, CHANNELS, Gt + noise, coherence=gamma2)
    e = only(diagnose(model, [loud], n_averages=n_avg).to_dict(), "sensor_gain")
    assert e["parameters"]["output"] == "y_a"
    np.testing.assert_allclose(e["parameters"]["gain"], 1.1, rtol=0.01)


def test_understated_noise_is_not_passed_off_as_an_effect(model, G):
    # the data carry 5x the noise the std column states: the residual is white, so the
    # answer is "no effect" with the factor, not a set of modes fitted to noise
    rng = np.random.default_rng(4)
    _, sigma = noisy(G, rng)
    noise = 5 * sigma / np.sqrt(2) * (rng.standard_normal(G.shape) + 1j * rng.standard_normal(G.shape))
    d = diagnose(model, [FrequencyData(W, CHANNELS, G + noise, std=sigma)]).to_dict()
    assert d["effects"] == [] and d["residual_test"]["explained"] is False
    assert "white" in d["verdict"] and "understated" in d["verdict"]


def test_the_models_own_response_is_no_effect(model, G):
    # a "measurement" that is the model's response (rounding only), noise estimated
    d = diagnose(model, [FrequencyData(W, CHANNELS, G)]).to_dict()
    assert d["effects"] == [] and d["verdict"].startswith("no effect")


def test_a_level_without_shared_channels_takes_no_part(model, G):
    fd = measurement(G, 3, level=1.0)
    other = FrequencyData(W, (("zz", "u"),), G[:1], std=fd.std[:1], excitation_level=2.0)
    d = diagnose(model, [fd, other]).to_dict()
    assert d["levels"] == [1.0] and d["effects"] == []


def test_very_short_measurements_still_show_a_gross_error(model):
    w = np.array([100.0, 300.0, 800.0])
    G3 = channel_matrix(model, w)
    fd = FrequencyData(w, CHANNELS, G3 * 1.2, std=1e-3 * np.abs(G3))
    d = diagnose(model, [fd]).to_dict()
    assert d["residual_test"]["explained"] is False and d["effects"]


def test_level_dependent_mode_beside_a_linear_delay(model):
    levels = [(1.0, 542.3), (2.0, 536.0), (4.0, 524.0)]
    tau = 0.4e-3
    fds = [measurement(shifted_mode_response(model, 1, w_, 0.0107) * np.exp(-S * tau), 40 + k, level=lv)
           for k, (lv, w_) in enumerate(levels)]
    rep = diagnose(model, fds)
    d = rep.to_dict()
    by = {e["kind"]: e for e in d["effects"]}
    assert sorted(by) == ["nonlinearity", "time_delay"]
    np.testing.assert_allclose(by["time_delay"]["parameters"]["tau_s"], tau, rtol=0.01)
    assert by["nonlinearity"]["parameters"]["trend"] == "decreasing"
    assert by["nonlinearity"]["realised"] is False and by["time_delay"]["realised"] is True
    # the linear part is realised (Pade states), the level-dependent mode is left out and said so
    assert rep.augmented is not None and rep.augmented.model.n_states == 4 + 2 * 4
    assert d["augmentation"]["left_out"] == ["nonlinearity(mode_index=1)"]
    assert any("no linear realisation" in n for n in d["notes"])
