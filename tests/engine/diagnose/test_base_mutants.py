"""The effect machinery (app/engine/diagnose/base.py): composition, residual, fit, covariance and
the delta-method confidence.

Checked against the definition ``Out (G0 + Add) In``, the chi-square ``2 sum |r / sigma|^2``, the
closed-form least-squares gain and its variance ``1 / (2 sum |G|^2 / sigma^2)``, ``inv(J^T J)`` by
numpy, and the derivative of ``exp`` for a lag's bandwidth.
"""

from __future__ import annotations

import numpy as np
import pytest

from app.engine.diagnose import base
from app.engine.diagnose.base import Components, Effect, Parts
from tests.engine.diagnose._flat import flat

OMEGA = np.geomspace(20.0, 2000.0, 30)


def test_parts_compose_multipliers_and_additions() -> None:
    sh = flat(OMEGA)
    n = sh.n
    p = Parts.identity(n)
    assert p.in_mult.dtype == np.complex128 and np.all(p.in_mult == 1) and np.all(p.out_mult == 1)
    assert np.all(p.add == 0) and p.add.dtype == np.complex128
    a, b, c = np.full(n, 2.0 + 1j), np.full(n, 0.5 + 0j), np.full(n, 3.0 - 1j)
    q = p.combine(Components(in_mult=a)).combine(Components(in_mult=b, out_mult=c))
    q = q.combine(Components(add=sh.G0)).combine(Components(add=sh.G0))
    np.testing.assert_allclose(q.in_mult, a * b)
    np.testing.assert_allclose(q.out_mult, c)
    np.testing.assert_allclose(q.response(sh.G0), c * (3 * sh.G0) * a * b, rtol=1e-14)


def test_response_of_effects_and_the_normalised_residual() -> None:
    sh0 = flat(OMEGA)
    effs = [Effect("input_gain", {"input": "u1"}, (1.5,)), Effect("time_delay", {}, (1e-3,))]
    on = sh0.in_idx == 0
    want = np.where(on, 1.5, 1.0) * np.exp(-sh0.s * 1e-3) * sh0.G0
    np.testing.assert_allclose(base.response_of(effs, sh0), want, rtol=1e-13)
    sh = flat(OMEGA, Gm=2.0 * sh0.G0)
    r = base.normalised_residual(sh0.G0, sh)
    assert r.size == 2 * sh.n
    np.testing.assert_allclose(r[: sh.n], np.sqrt(2) * (sh0.G0 / sh.sigma).real, rtol=1e-13)
    np.testing.assert_allclose(r[sh.n:], np.sqrt(2) * (sh0.G0 / sh.sigma).imag, rtol=1e-13)
    assert float(np.sum(r**2)) == pytest.approx(2 * np.sum(np.abs(sh0.G0 / sh.sigma) ** 2), rel=1e-13)


def test_kind_defaults() -> None:
    k = base.Kind()
    eff = Effect("x", {}, (1.0, 2.0, 3.0))
    lo, hi = k.bounds(eff, flat(OMEGA))
    assert lo.tolist() == [-np.inf] * 3 and hi.tolist() == [np.inf] * 3
    assert k.diff_step(eff) == np.sqrt(np.finfo(float).eps)
    assert k.plausibility(eff, flat(OMEGA)) is None and k.evidence(eff, flat(OMEGA)) == ""
    assert k.confidence(eff) is None and k.confidence_from_cov(eff, np.eye(3)) is None
    with pytest.raises(NotImplementedError):
        k.components(eff, np.zeros(3), flat(OMEGA))
    with pytest.raises(NotImplementedError):
        k.parameters(eff, np.zeros(3))


def _noisy_gain(g: float, seed: int = 1):
    sh0 = flat(OMEGA)
    on = sh0.in_idx == 1
    rng = np.random.default_rng(seed)
    sig = np.abs(sh0.G0) * rng.uniform(0.02, 0.2, sh0.n)
    Gm = np.where(on, g, 1.0) * sh0.G0 + sig * (rng.standard_normal(sh0.n) + 1j * rng.standard_normal(sh0.n))
    return sh0, on, sig, flat(OMEGA, Gm=Gm, sigma=sig)


def test_fit_of_a_gain_is_the_closed_form_with_its_variance() -> None:
    sh0, on, sig, sh = _noisy_gain(1.3)
    fit = base.fit_effects([Effect("input_gain", {"input": "u2"}, (1.0,))], [], sh)
    w = 1 / sig[on] ** 2
    g = np.sum(w * (np.conj(sh0.G0[on]) * sh.Gm[on]).real) / np.sum(w * np.abs(sh0.G0[on]) ** 2)
    assert fit.success and fit.effects[0].theta[0] == pytest.approx(g, rel=1e-7)
    model = np.where(on, g, 1.0) * sh0.G0
    assert fit.chi_square == pytest.approx(2 * np.sum(np.abs((sh.Gm - model) / sig) ** 2), rel=1e-9)
    assert fit.covariance[0, 0] == pytest.approx(1 / (2 * np.sum(w * np.abs(sh0.G0[on]) ** 2)), rel=1e-5)
    assert fit.others == ()


def test_fit_holds_the_fixed_effects_and_fits_two_free_ones() -> None:
    sh0 = flat(OMEGA)
    on = sh0.in_idx == 1
    Gm = np.where(on, 0.8, 1.0) * np.exp(-sh0.s * 2e-3) * 1.1 * sh0.G0
    sh = flat(OMEGA, Gm=Gm)
    fixed = [Effect("sensor_gain", {"output": "y1"}, (1.1,)), Effect("sensor_gain", {"output": "y2"}, (1.1,))]
    fit = base.fit_effects([Effect("input_gain", {"input": "u2"}, (1.0,)), Effect("time_delay", {}, (1.9e-3,))],
                           fixed, sh)
    assert fit.effects[0].theta[0] == pytest.approx(0.8, rel=1e-8)
    assert fit.effects[1].theta[0] == pytest.approx(2e-3, rel=1e-8)
    assert fit.chi_square < 1e-12 and fit.covariance.shape == (2, 2)


def test_fit_with_nothing_free_is_the_chi_square_of_the_fixed() -> None:
    sh0, on, sig, sh = _noisy_gain(1.3)
    fixed = [Effect("input_gain", {"input": "u2"}, (1.2,))]
    fit = base.fit_effects([], fixed, sh)
    model = np.where(on, 1.2, 1.0) * sh0.G0
    assert fit.chi_square == pytest.approx(2 * np.sum(np.abs((sh.Gm - model) / sig) ** 2), rel=1e-12)
    assert fit.covariance is None and fit.success and fit.message == "nothing to fit" and fit.effects == ()


def test_fit_starts_inside_the_bounds() -> None:
    """A start exactly on the bound (tau = 0.05 s) is moved inside, so the solver accepts it."""
    sh0 = flat(OMEGA)
    sh = flat(OMEGA, Gm=np.exp(-sh0.s * 0.049) * sh0.G0)
    fit = base.fit_effects([Effect("time_delay", {}, (0.05,))], [], sh)
    assert fit.effects[0].theta[0] == pytest.approx(0.049, rel=1e-8)
    fit = base.fit_effects([Effect("time_delay", {}, (-0.05,))], [], flat(OMEGA, Gm=np.exp(sh0.s * 0.049) * sh0.G0))
    assert fit.effects[0].theta[0] == pytest.approx(-0.049, rel=1e-8)


def test_gauss_newton_covariance_of_badly_scaled_columns() -> None:
    rng = np.random.default_rng(0)
    J = rng.standard_normal((40, 3)) * np.array([1e-12, 1.0, 1e8])
    cov = base.gauss_newton_covariance(J)
    np.testing.assert_allclose(cov, np.linalg.inv(J.T @ J), rtol=1e-8)
    J[:, 1] = 0.0
    cov = base.gauss_newton_covariance(J)
    assert np.all(cov[1] == 0) and np.all(np.isfinite(cov))
    np.testing.assert_allclose(cov[np.ix_([0, 2], [0, 2])], np.linalg.inv(J[:, [0, 2]].T @ J[:, [0, 2]]), rtol=1e-8)


def test_public_confidence_by_the_delta_method() -> None:
    """A lag's bandwidth is exp(theta): its std is exp(theta) times theta's; scaled covariance."""
    eff = Effect("actuator_lag", {"input": "u1"}, (np.log(200.0),))
    out = base.public_confidence(eff, np.array([[0.01]]), scale=4.0)
    sd = 200.0 * 0.2
    assert out["bandwidth_rad_s"]["std"] == pytest.approx(sd, rel=1e-5)
    assert out["bandwidth_rad_s"]["ci95_low"] == pytest.approx(200.0 - 1.96 * sd, rel=1e-5)
    assert out["bandwidth_rad_s"]["ci95_high"] == pytest.approx(200.0 + 1.96 * sd, rel=1e-5)
    assert "input" not in out
    out = base.public_confidence(Effect("time_delay", {}, (2e-3,)), np.array([[1e-8]]))
    assert out == {"tau_s": {"std": pytest.approx(1e-4, rel=1e-6), "ci95_low": pytest.approx(2e-3 - 1.96e-4, rel=1e-6),
                             "ci95_high": pytest.approx(2e-3 + 1.96e-4, rel=1e-6)}}
    assert base.public_confidence(eff, None) == {}
    neg = base.public_confidence(eff, np.array([[-1.0]]))
    assert neg["bandwidth_rad_s"]["std"] == 0.0


def test_public_confidence_of_a_large_parameter_and_a_structured_kind() -> None:
    eff = Effect("input_gain", {"input": "u1"}, (4e3,))
    out = base.public_confidence(eff, np.array([[2.5]]))
    assert out["gain"]["std"] == pytest.approx(np.sqrt(2.5), rel=1e-6)
    nl = Effect("nonlinearity", {"mode_index": 0}, (300.0, 0.02, 290.0, 0.02),
                {"levels": [1.0, 2.0], "omega_model_rad_s": 300.0})
    out = base.public_confidence(nl, np.diag([1.0, 0.0, 4.0, 0.0]), scale=9.0)
    assert out["per_level"][1]["omega_rad_s"]["std"] == pytest.approx(6.0, rel=1e-12)


def test_fit_of_three_free_effects_splits_the_parameters() -> None:
    sh0 = flat(OMEGA)
    Gm = np.where(sh0.in_idx == 0, 1.2, 0.7) * np.exp(-sh0.s * 1e-3) * sh0.G0
    free = [Effect("input_gain", {"input": "u1"}, (1.0,)), Effect("input_gain", {"input": "u2"}, (1.0,)),
            Effect("time_delay", {}, (0.9e-3,))]
    fit = base.fit_effects(free, [], flat(OMEGA, Gm=Gm))
    assert [e.theta[0] for e in fit.effects] == pytest.approx([1.2, 0.7, 1e-3], rel=1e-8)
    assert isinstance(fit.message, str) and fit.message not in ("", "None")


def test_fit_stops_at_the_bound_and_accepts_a_start_outside_it() -> None:
    """A delay of 0.08 s lies beyond the search limit 0.05 s: the fit ends on the limit; a start
    outside the bounds is brought inside first."""
    sh0 = flat(np.geomspace(1.0, 40.0, 30))
    sh = flat(np.geomspace(1.0, 40.0, 30), Gm=np.exp(-sh0.s * 0.08) * sh0.G0)
    fit = base.fit_effects([Effect("time_delay", {}, (0.04,))], [], sh)
    assert fit.effects[0].theta[0] == pytest.approx(0.05, abs=1e-6)
    for start, tau in ((0.06, 0.049), (-0.06, -0.049)):
        sh = flat(OMEGA, Gm=np.exp(-flat(OMEGA).s * tau) * flat(OMEGA).G0)
        fit = base.fit_effects([Effect("time_delay", {}, (start,))], [], sh)
        assert fit.effects[0].theta[0] == pytest.approx(tau, rel=1e-8)


def test_fit_uses_each_kinds_own_bounds() -> None:
    """A lag's bounds come from the measured band, a mode shift's from its effect's model mode."""
    sh0 = flat(OMEGA)
    on = sh0.in_idx == 0
    Gm = np.where(on, 1 / (1 + sh0.s / 150.0), 1.0) * sh0.G0
    fit = base.fit_effects([Effect("actuator_lag", {"input": "u1"}, (np.log(100.0),))], [], flat(OMEGA, Gm=Gm))
    assert np.exp(fit.effects[0].theta[0]) == pytest.approx(150.0, rel=1e-7)
    lam = complex(-6.0, 300.0 * np.sqrt(1 - 0.02**2))
    R = 1e-2 * sh0.G0
    new = complex(-0.03 * 320.0, 320.0 * np.sqrt(1 - 0.03**2))
    pair = lambda r, p: r / (sh0.s - p) + np.conj(r) / (sh0.s - np.conj(p))  # noqa: E731
    sh = flat(OMEGA, Gm=sh0.G0 + pair(R, new) - pair(R, lam))
    eff = Effect("mode_shift", {"mode_index": 0}, (310.0, 0.025),
                 {"Rpt": R, "lam": lam, "omega_model_rad_s": 300.0, "zeta_model": 0.02})
    fit = base.fit_effects([eff], [], sh)
    assert fit.effects[0].theta == pytest.approx((320.0, 0.03), rel=1e-7)


def test_public_confidence_leaves_out_parameters_that_do_not_move() -> None:
    """A mode shift reports its model mode's frequency, damping and index: constants, no interval."""
    eff = Effect("mode_shift", {"mode_index": 0}, (310.0, 0.025),
                 {"Rpt": np.zeros(1), "lam": complex(-6.0, 300.0), "omega_model_rad_s": 300.0, "zeta_model": 0.02})
    out = base.public_confidence(eff, np.diag([4.0, 1e-6]))
    assert sorted(out) == ["omega_rad_s", "zeta"]
    assert out["omega_rad_s"]["std"] == pytest.approx(2.0, rel=1e-6)
