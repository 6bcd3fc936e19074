"""Identification (app.engine.identification.identify) on data generated from known models with noise.

Every case builds a model with known poles, evaluates it with app.engine.core.frequency
(not the identification code), adds complex Gaussian noise at a stated level, and
checks the identified poles and the fit against the truth.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.engine.core.errors import InvalidParameterError, UnknownChannelError
from app.engine.core.fdata import FrequencyData
from app.engine.core.frequency import frequency_response
from app.engine.core.statespace import StateSpace, natural_frequency_damping
from app.engine.identification import identify as identify_module
from app.engine.identification.identify import _Problem, identify
from tests.helpers import PUBLISHED_MODELS

REFERENCE = PUBLISHED_MODELS  # the shipped copy of ../shared/reference/published_models.json


def modal_model(
    wn: list[float], zeta: list[float], phi_out: np.ndarray, phi_in: np.ndarray,
    outputs: list[str], inputs: list[str], real_poles: list[float] | None = None,
) -> StateSpace:
    """Second-order modes x'' + 2 zeta wn x' + wn^2 x = phi_in^T u, y = phi_out x."""
    n = len(wn)
    nr = len(real_poles or [])
    A = np.zeros((2 * n + nr, 2 * n + nr))
    B = np.zeros((2 * n + nr, phi_in.shape[0]))
    C = np.zeros((phi_out.shape[0], 2 * n + nr))
    for k in range(n):
        A[2 * k, 2 * k + 1] = 1.0
        A[2 * k + 1, 2 * k] = -wn[k] ** 2
        A[2 * k + 1, 2 * k + 1] = -2 * zeta[k] * wn[k]
        B[2 * k + 1] = phi_in[:, k]
        C[:, 2 * k] = phi_out[:, k]
    for j, p in enumerate(real_poles or []):
        A[2 * n + j, 2 * n + j] = p
        B[2 * n + j] = phi_in[:, n + j]
        C[:, 2 * n + j] = phi_out[:, n + j]
    return StateSpace.from_arrays(A, B, C, inputs=inputs, outputs=outputs)


def measure(
    sys: StateSpace, w: np.ndarray, level: float, kind: str = "relative", seed: int = 0,
    with_std: bool = False,
) -> tuple[FrequencyData, float]:
    """FRF of ``sys`` on every channel plus complex noise; returns data and the noise's NRMSE.

    ``relative``: sigma = level |G|; ``additive``: sigma = level * max |G| of the channel.
    """
    g = frequency_response(sys, w)
    chans = tuple((o, i) for o in sys.outputs for i in sys.inputs)
    G = g.reshape(len(chans), w.size)
    rng = np.random.default_rng(seed)
    if kind == "relative":
        sigma = level * np.abs(G)
    else:
        sigma = level * np.max(np.abs(G), axis=1, keepdims=True) * np.ones(G.shape)
    e = sigma * (rng.standard_normal(G.shape) + 1j * rng.standard_normal(G.shape)) / np.sqrt(2.0)
    meas = G + e
    fd = FrequencyData(w, chans, meas, std=sigma if with_std else None)
    return fd, float(np.sqrt(np.sum(np.abs(e) ** 2) / np.sum(np.abs(meas) ** 2)))


def assert_poles_match(result_poles: list[dict], wn: list[float], zeta: list[float]) -> None:
    got = sorted((p["omega_n_rad_s"], p["zeta"]) for p in result_poles if not p["real"])
    assert len(got) == len(wn)
    for (w_got, z_got), w_true, z_true in zip(got, sorted(wn), [z for _, z in sorted(zip(wn, zeta, strict=False))], strict=True):
        assert w_got == pytest.approx(w_true, rel=2e-3)  # natural frequency within 0.2 %
        assert z_got == pytest.approx(z_true, rel=5e-2)  # damping ratio within 5 %


FOUR_WN = [204.0, 546.0, 1503.0, 2400.0]
FOUR_ZETA = [0.03, 0.012, 0.02, 0.015]
PHI_OUT = np.array([[1.0, 0.6, -0.8, 0.4], [0.5, -1.0, 0.7, 0.9]])
PHI_IN = 1e4 * np.array([[1.0, 0.3, 0.5, -0.6], [0.4, 1.2, -0.9, 0.7]])


def four_mode() -> StateSpace:
    return modal_model(FOUR_WN, FOUR_ZETA, PHI_OUT, PHI_IN, ["y_a", "y_t"], ["u", "w"])


def two_mode(outputs: int = 2, inputs: int = 2) -> StateSpace:
    po = np.array([[1.0, 0.7], [0.4, -1.0], [0.8, 0.2]])[:outputs]
    pi = 1e4 * np.array([[1.0, 0.5], [0.3, 1.1], [-0.6, 0.9]])[:inputs]
    return modal_model([204.0, 546.0], [0.17, 0.011], po, pi,
                       ["y_a", "y_t", "y_b"][:outputs], ["u", "w", "v"][:inputs])


def test_order_8_fits_four_mode_system_to_the_noise() -> None:
    w = np.logspace(np.log10(100.0), np.log10(3000.0), 1000)
    fd, noise_nrmse = measure(four_mode(), w, 0.01, "relative", seed=1)  # 1 % relative noise
    r = identify(fd, 8)
    assert r.converged and r.order == 8 and r.model.n_states == 8
    assert_poles_match(list(r.poles), FOUR_WN, FOUR_ZETA)
    assert r.fit.nrmse <= 1.2 * noise_nrmse
    assert r.warnings == ()
    assert r.model.is_stable()
    assert r.weighting == "relative"
    assert r.noise.level == pytest.approx(0.01, rel=0.15)
    assert set(r.model.inputs) == {"u", "w"} and set(r.model.outputs) == {"y_a", "y_t"}
    d = r.fit_dict()
    for key in ("nrmse", "fit_percent", "per_channel", "poles", "n_params", "aic", "bic",
                "iterations", "converged", "weighting", "noise_level", "warnings"):
        assert key in d
    assert len(d["per_channel"]) == 4


@pytest.mark.parametrize(("outputs", "inputs", "kind", "with_std"), [
    (2, 2, "additive", False), (1, 3, "relative", True), (3, 1, "additive", True),
])
def test_order_4_fits_two_mode_system(outputs: int, inputs: int, kind: str, with_std: bool) -> None:
    w = np.linspace(60.0, 1200.0, 800)
    fd, noise_nrmse = measure(two_mode(outputs, inputs), w, 0.003, kind, seed=2, with_std=with_std)
    r = identify(fd, 4)
    assert r.converged
    assert r.weighting == ("std" if with_std else "relative")
    assert_poles_match(list(r.poles), [204.0, 546.0], [0.17, 0.011])
    assert r.fit.nrmse <= 1.2 * noise_nrmse
    assert r.warnings == ()


def test_odd_order_with_a_real_pole() -> None:
    po = np.array([[1.0, 2.0]])
    pi = np.array([[3e4, 5e2]])
    sys = modal_model([400.0], [0.02], po, pi, ["y"], ["u"], real_poles=[-150.0])
    w = np.logspace(1, np.log10(2000.0), 600)
    fd, noise_nrmse = measure(sys, w, 0.005, "relative", seed=4)
    r = identify(fd, 3)
    reals = [p for p in r.poles if p["real"]]
    assert len(reals) == 1 and reals[0]["omega_n_rad_s"] == pytest.approx(150.0, rel=2e-3)
    assert_poles_match([p for p in r.poles if not p["real"]], [400.0], [0.02])
    assert r.fit.nrmse <= 1.2 * noise_nrmse


@pytest.mark.parametrize(("model", "true_order", "max_order"), [("two", 4, 8), ("four", 8, 11)])
def test_auto_picks_the_true_order_on_clean_data(model: str, true_order: int, max_order: int) -> None:
    sys = two_mode() if model == "two" else four_mode()
    w = np.logspace(np.log10(60.0), np.log10(3000.0), 600)
    fd, noise_nrmse = measure(sys, w, 0.002, "relative", seed=3)
    r = identify(fd, "auto", max_order=max_order)
    assert r.order == true_order
    orders = [c.order for c in r.candidates]
    assert orders[: true_order + 1] == list(range(1, true_order + 2))  # it looked past the truth
    chosen = next(c for c in r.candidates if c.order == true_order)
    assert all(chosen.bic <= c.bic for c in r.candidates if c.bic is not None)
    assert r.fit.nrmse <= 1.2 * noise_nrmse
    # lower orders cannot reach the noise: their errors are reported, and larger
    assert all(c.nrmse > 2 * noise_nrmse for c in r.candidates if c.order < true_order)


def eq_5_20() -> StateSpace:
    d = json.loads(REFERENCE.read_text())["eq_5_20_identified"]
    B = np.column_stack([d["B_u"], d["B_w"]])
    return StateSpace.from_arrays(np.array(d["A"]), B, np.eye(4)[:2], inputs=["u", "w"], outputs=["y_a", "y_t"])


def test_eq_5_20_recovered_in_measured_output_form() -> None:
    truth = eq_5_20()
    w = np.logspace(np.log10(50.0), np.log10(1500.0), 600)
    fd, noise_nrmse = measure(truth, w, 0.005, "relative", seed=5)
    r = identify(fd, 4, velocity_outputs=True, state_form="measured_outputs")
    sys = r.model
    assert sys.outputs == ("y_a", "y_t", "dy_a", "dy_t") and sys.states == sys.outputs
    np.testing.assert_allclose(sys.C, np.eye(4), atol=1e-12)
    # states are the measured outputs: d(y)/dt is the velocity state, C B = 0
    np.testing.assert_allclose(sys.A[:2], [[0, 0, 1, 0], [0, 0, 0, 1]], atol=1e-6 * np.abs(sys.A).max())
    np.testing.assert_allclose(sys.B[:2], 0.0, atol=1e-9 * np.abs(sys.B).max())
    got = np.sort_complex(np.linalg.eigvals(sys.A))
    ref = np.sort_complex(np.linalg.eigvals(truth.A))
    np.testing.assert_allclose(np.abs(got - ref) / np.abs(ref), 0.0, atol=5e-3)  # within 0.5 %
    wn_got, z_got = natural_frequency_damping(got)
    wn_ref, z_ref = natural_frequency_damping(ref)
    np.testing.assert_allclose(wn_got, wn_ref, rtol=2e-3)
    np.testing.assert_allclose(z_got, z_ref, rtol=5e-2)
    assert r.fit.nrmse <= 1.2 * noise_nrmse
    # velocity outputs are j omega times the displacement outputs (physics, not the fit)
    g = frequency_response(sys, w)
    np.testing.assert_allclose(g[2:], 1j * w[None, None, :] * g[:2], rtol=1e-8, atol=1e-12 * np.abs(g[2:]).max())
    # and the model's displacement channels match eq. 5.20's noise-free response
    g_true = frequency_response(truth, w)
    rel = np.sqrt(np.sum(np.abs(g[:2] - g_true) ** 2) / np.sum(np.abs(g_true) ** 2))
    assert rel < noise_nrmse


def test_relative_degree_two_gives_cb_zero() -> None:
    w = np.linspace(60.0, 1200.0, 500)
    fd, noise_nrmse = measure(two_mode(), w, 0.003, "relative", seed=6)
    r = identify(fd, 4, relative_degree=2)
    np.testing.assert_allclose(r.model.C @ r.model.B, 0.0, atol=1e-9 * np.abs(r.model.C).max() * np.abs(r.model.B).max())
    assert r.fit.nrmse <= 1.2 * noise_nrmse  # the truth has C B = 0, so nothing is lost
    assert r.relative_degree == 2


def test_light_mode_outside_the_order_is_reported() -> None:
    # two strong modes and a light one at 900 rad/s carrying ~5 % of the response
    po = np.array([[1.0, 0.7, 0.3], [0.4, -1.0, 0.2]])
    pi = 1e4 * np.array([[1.0, 0.5, 0.6], [0.3, 1.1, -0.5]])
    sys = modal_model([204.0, 546.0, 900.0], [0.03, 0.012, 0.005], po, pi, ["y_a", "y_t"], ["u", "w"])
    w = np.logspace(np.log10(80.0), np.log10(1500.0), 800)
    fd, noise_nrmse = measure(sys, w, 0.003, "relative", seed=7)
    r = identify(fd, 4)
    text = " ".join(r.warnings)
    assert "lightly damped mode near" in text
    near = [float(t.split("near ")[1].split(" rad/s")[0]) for t in r.warnings if "lightly damped mode near" in t]
    assert any(abs(x - 900.0) / 900.0 < 0.02 for x in near)
    assert r.fit.chi2_per_dof is not None and r.fit.chi2_per_dof > 1.5
    # the right order finds all three and says nothing
    r6 = identify(fd, 6)
    assert r6.warnings == ()
    assert r6.fit.nrmse <= 1.2 * noise_nrmse


def test_pole_outside_the_band_is_reported() -> None:
    po = np.array([[1.0, 0.7, 2.0]])
    pi = 1e4 * np.array([[1.0, 0.5, 3.0]])
    sys = modal_model([204.0, 546.0, 2500.0], [0.03, 0.012, 0.02], po, pi, ["y"], ["u"])
    w = np.linspace(100.0, 1000.0, 600)
    fd, _ = measure(sys, w, 0.002, "relative", seed=8)
    r = identify(fd, 6)
    assert any("outside the fitted band" in t for t in r.warnings)


def test_non_convergence_is_reported(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(identify_module, "MAX_NFEV", 2)
    w = np.linspace(60.0, 1200.0, 400)
    fd, _ = measure(two_mode(), w, 0.003, "relative", seed=9)
    r = identify(fd, 4)
    assert not r.converged
    assert any("did not converge" in t for t in r.warnings)


def test_variable_projection_jacobian_matches_finite_differences() -> None:
    from scipy.optimize._numdiff import approx_derivative

    rng = np.random.default_rng(3)
    for rel_deg in (1, 2):
        for p, m, nc, nr in [(2, 2, 2, 1), (3, 2, 2, 0), (1, 1, 1, 1)]:
            f = 40
            s = 1j * np.linspace(1.0, 10.0, f)
            Y = rng.standard_normal((p, m, f)) + 1j * rng.standard_normal((p, m, f))
            W = rng.uniform(0.5, 2.0, (p, m, f))
            prob = _Problem(s, Y, W, nc, nr, [0] * nc, [m - 1] * nr, rel_deg)
            theta = np.r_[np.log(rng.uniform(2, 9, nc)), rng.uniform(-3, -1, nc), np.log(rng.uniform(1, 5, nr)),
                          rng.standard_normal(prob.n_theta() - 2 * nc - nr)]
            J = prob.jac(theta)
            Jn = approx_derivative(prob.residual, theta, method="3-point")
            assert np.max(np.abs(J - Jn)) < 1e-6 * np.max(np.abs(Jn))


def test_refusals_name_the_field() -> None:
    w = np.linspace(60.0, 1200.0, 200)
    fd, _ = measure(two_mode(), w, 0.003, "relative", seed=10)
    cases = [
        (dict(order=0), "order"),
        (dict(order=21), "order"),
        (dict(order=4, weighting="std"), "weighting"),
        (dict(order=4, weighting="bogus"), "weighting"),
        (dict(order=6, state_form="measured_outputs"), "state_form"),
        (dict(order="auto", state_form="measured_outputs"), "state_form"),
        (dict(order=4, omega_min_rad_s=5000.0), "omega_min_rad_s"),
        (dict(order="sixteen"), "order"),
    ]
    for kwargs, fieldname in cases:
        with pytest.raises(InvalidParameterError) as exc:
            identify(fd, **kwargs)
        assert exc.value.field == fieldname, kwargs
    with pytest.raises(UnknownChannelError):
        identify(fd, 4, outputs=["y_z"])
    small = fd.select(omega_min_rad_s=100.0, omega_max_rad_s=118.0)  # 4 frequencies, 32 values
    assert small.points == 4
    with pytest.raises(InvalidParameterError) as exc:
        identify(small, 8)
    assert exc.value.field == "order"


def test_data_with_nothing_to_find_is_reported_or_refused() -> None:
    rng = np.random.default_rng(12)
    w = np.linspace(10.0, 1000.0, 300)
    noise_only = (rng.standard_normal((1, 300)) + 1j * rng.standard_normal((1, 300))) / np.sqrt(2)
    r = identify(FrequencyData(w, (("y", "u"),), noise_only), "auto", max_order=6)
    assert any("little to identify" in t for t in r.warnings)
    for g in (np.zeros((1, 300), dtype=complex), 1e200 * (1.0 / (1j * w + 3.0))[None, :]):
        with pytest.raises(InvalidParameterError) as exc:
            identify(FrequencyData(w, (("y", "u"),), g), 2)
        assert exc.value.field == "channels"


def test_missing_channel_is_predicted_from_the_shared_modes() -> None:
    # three of the four channels measured; rank-one modes tie y_t/u to the other three
    w = np.linspace(60.0, 1200.0, 600)
    full, _ = measure(two_mode(), w, 0.003, "relative", seed=13)
    keep = [0, 1, 3]  # (y_a, u), (y_a, w), (y_t, w)
    fd = FrequencyData(w, tuple(full.channels[k] for k in keep), full.response[keep])
    assert ("y_t", "u") not in fd.channels
    r = identify(fd, 4)
    assert r.model.outputs == ("y_a", "y_t") and r.model.inputs == ("u", "w")
    assert_poles_match(list(r.poles), [204.0, 546.0], [0.17, 0.011])
    g = frequency_response(r.model, w)[1, 0]
    g_true = frequency_response(two_mode(), w)[1, 0]
    assert np.sqrt(np.sum(np.abs(g - g_true) ** 2) / np.sum(np.abs(g_true) ** 2)) < 0.02


def test_a_pole_the_data_do_not_support_is_reported() -> None:
    w = np.linspace(60.0, 1200.0, 800)
    fd, noise_nrmse = measure(two_mode(), w, 0.003, "relative", seed=2)
    r = identify(fd, 5)  # one more pole than the two modes need
    assert any("hardly support" in t for t in r.warnings)
    assert_poles_match([p for p in r.poles if not p["real"]], [204.0, 546.0], [0.17, 0.011])
    assert identify(fd, 4).warnings == ()  # the right order: nothing to say


def test_eq_5_20_with_measured_velocities_gives_back_its_matrices() -> None:
    # all four outputs measured (C = I): the measured-output form is unique, so the
    # identified A and B must be eq. 5.20's own matrices
    d = json.loads(REFERENCE.read_text())["eq_5_20_identified"]
    A = np.array(d["A"])
    B = np.column_stack([d["B_u"], d["B_w"]])
    names = ["y_a", "y_t", "dy_a", "dy_t"]
    truth = StateSpace.from_arrays(A, B, np.eye(4), inputs=["u", "w"], outputs=names)
    w = np.logspace(np.log10(50.0), np.log10(1500.0), 600)
    fd, noise_nrmse = measure(truth, w, 0.002, "relative", seed=14)
    r = identify(fd, 4, state_form="measured_outputs")
    assert r.model.states == tuple(names)
    scale_a = np.abs(A).max(axis=1, keepdims=True)
    np.testing.assert_allclose(r.model.A / scale_a, A / scale_a, atol=5e-3)
    np.testing.assert_allclose(r.model.B, B, atol=5e-3 * np.abs(B).max())
    assert r.fit.nrmse <= 1.2 * noise_nrmse
    with pytest.raises(InvalidParameterError) as exc:
        identify(fd, 4, velocity_outputs=True)  # dy_a is already measured
    assert exc.value.field == "velocity_outputs"


def test_coherence_column_sets_weights_and_noise() -> None:
    w = np.linspace(60.0, 1200.0, 600)
    sys = two_mode()
    g = frequency_response(sys, w).reshape(4, -1)
    coh = np.full(g.shape, 0.98)
    n_avg = 50.0
    sigma = np.abs(g) * np.sqrt((1 - coh) / (coh * n_avg))
    rng = np.random.default_rng(15)
    e = sigma * (rng.standard_normal(g.shape) + 1j * rng.standard_normal(g.shape)) / np.sqrt(2)
    fd = FrequencyData(w, tuple((o, i) for o in sys.outputs for i in sys.inputs), g + e, coherence=coh)
    r = identify(fd, 4, n_averages=n_avg)
    assert r.weighting == "coherence" and r.noise.source == "coherence"
    noise_nrmse = np.sqrt(np.sum(np.abs(e) ** 2) / np.sum(np.abs(g + e) ** 2))
    assert r.noise.level == pytest.approx(noise_nrmse, rel=0.1)
    assert r.fit.nrmse <= 1.2 * noise_nrmse
    assert r.fit.chi2_per_dof == pytest.approx(1.0, abs=0.15)


@settings(max_examples=12, deadline=None, derandomize=True)
@given(
    n_modes=st.integers(1, 3),
    base=st.floats(50.0, 500.0),
    ratios=st.lists(st.floats(1.5, 3.0), min_size=2, max_size=2),
    zetas=st.lists(st.floats(0.005, 0.1), min_size=3, max_size=3),
    signs=st.lists(st.sampled_from([-1.0, 1.0]), min_size=12, max_size=12),
    mags=st.lists(st.floats(0.3, 1.0), min_size=12, max_size=12),
)
def test_random_structures_are_recovered_without_luck(
    n_modes: int, base: float, ratios: list[float], zetas: list[float], signs: list[float], mags: list[float],
) -> None:
    """Random well-separated modes on 2 x 2 channels: the vector-fitting start must not
    depend on lucky starting poles."""
    wn = [base]
    for r in ratios[: n_modes - 1]:
        wn.append(wn[-1] * r)
    shape = np.array(signs) * np.array(mags)
    po = shape[:6].reshape(2, 3)[:, :n_modes]
    pi = 1e4 * shape[6:].reshape(2, 3)[:, :n_modes]
    sys = modal_model(wn, zetas[:n_modes], po, pi, ["y_a", "y_t"], ["u", "w"])
    w = np.logspace(np.log10(wn[0] / 3), np.log10(wn[-1] * 3), 500)
    fd, noise_nrmse = measure(sys, w, 0.002, "relative", seed=16)
    r = identify(fd, 2 * n_modes)
    assert_poles_match(list(r.poles), wn, zetas[:n_modes])
    assert r.fit.nrmse <= 1.2 * noise_nrmse
