"""``mode_participation`` (app/engine/diagnose/participation.py): ratios, factor, limits, realisation.

The added response is checked against the modal sum written out here; the realisation against the
response of the block-diagonal model computed by direct solves ``C (sI - A)^-1 B`` (numpy): the
untouched block plus the moved block with its residue scaled by ``beta_o alpha_i``.
"""

from __future__ import annotations

import numpy as np
import pytest

from app.engine.diagnose import participation
from app.engine.diagnose.base import KINDS, Effect
from tests.engine.diagnose._flat import flat

OMEGA = np.geomspace(100.0, 1000.0, 25)
W0, Z0 = 300.0, 0.02
LAM = complex(-Z0 * W0, W0 * np.sqrt(1 - Z0**2))


def effect(theta, gauge: int = 0, m: int = 2) -> Effect:
    inputs = ("u1", "u2", "u3")[:m]
    sh = flat(OMEGA)
    Rpt = (1.0 + 0.3j) * sh.G0 * 1e-2
    return Effect("mode_participation", {"mode_index": 2}, tuple(float(v) for v in theta), {
        "lam": LAM, "Rpt": Rpt, "omega_model_rad_s": W0, "zeta_model": Z0, "mode_name": "second",
        "p": 2, "m": m, "gauge": gauge, "outputs": ("y1", "y2"), "inputs": inputs})


def pair(R, lam, s):
    return R / (s - lam) + np.conj(R) / (s - np.conj(lam))


def test_ratios_leave_the_gauge_input_at_one() -> None:
    beta, alpha = participation._ratios(effect([W0, Z0, 1.1, 0.9, 1.3, 0.7], gauge=1, m=3),
                                        np.array([W0, Z0, 1.1, 0.9, 1.3, 0.7]))
    assert beta.tolist() == [1.1, 0.9] and alpha.tolist() == [1.3, 1.0, 0.7]


def test_components_scale_the_residue_per_output_and_input() -> None:
    sh = flat(OMEGA)
    th = np.array([310.0, 0.03, 1.2, 0.8, 1.5])
    eff = effect(th, gauge=0)
    c = KINDS["mode_participation"].components(eff, th, sh)
    beta, alpha = np.array([1.2, 0.8]), np.array([1.0, 1.5])
    R = eff.data["Rpt"]
    new = complex(-0.03 * 310.0, 310.0 * np.sqrt(1 - 0.03**2))
    want = pair(beta[sh.out_idx] * alpha[sh.in_idx] * R, new, sh.s) - pair(R, LAM, sh.s)
    np.testing.assert_allclose(c.add, want, rtol=1e-12, atol=1e-13 * np.abs(want).max())
    assert c.in_mult is None and c.out_mult is None


def test_bounds() -> None:
    lo, hi = KINDS["mode_participation"].bounds(effect([W0, Z0, 1, 1, 1]), flat(OMEGA))
    np.testing.assert_allclose(lo, [150.0, 1e-5, 0.1, 0.1, 0.1], rtol=1e-15)
    np.testing.assert_allclose(hi, [600.0, 0.95, 10.0, 10.0, 10.0], rtol=1e-15)


def test_parameters_and_confidence() -> None:
    th = [305.0, 0.025, 1.2, 0.8, 1.5]
    eff = effect(th, gauge=0)
    p = KINDS["mode_participation"].parameters(eff, np.array(th))
    assert p == {"mode_index": 2, "mode": "second", "omega_rad_s": 305.0, "zeta": 0.025,
                 "omega_model_rad_s": W0, "zeta_model": Z0, "input_participation": {"u1": 1.0, "u2": 1.5},
                 "output_participation": {"y1": 1.2, "y2": 0.8}, "gauge_input": "u1"}
    cov = np.diag([4.0, 1e-6, 0.01, 0.04, -1.0])
    out = KINDS["mode_participation"].confidence_from_cov(eff, cov)
    assert out["omega_rad_s"] == {"std": 2.0, "ci95_low": 305.0 - 3.92, "ci95_high": 305.0 + 3.92}
    assert out["zeta"]["std"] == pytest.approx(1e-3, rel=1e-12)
    assert out["output_participation"][1]["y2"]["std"] == pytest.approx(0.2, rel=1e-12)
    assert out["output_participation"][0]["y1"]["ci95_low"] == pytest.approx(1.2 - 0.196, rel=1e-12)
    assert out["input_participation"] == [{"u2": {"std": 0.0, "ci95_low": 1.5, "ci95_high": 1.5}}]
    out = KINDS["mode_participation"].confidence_from_cov(effect(th, gauge=1), np.diag([1, 1, 1, 1, 0.09]))
    assert list(out["input_participation"][0]) == ["u1"]
    assert out["input_participation"][0]["u1"]["std"] == pytest.approx(0.3, rel=1e-12)


@pytest.mark.parametrize(("th", "bad"), [
    ([W0, 0.51, 1, 1, 1], "is above 0.5"), ([W0, 0.5, 1, 1, 1], None),
    ([0.69 * W0, Z0, 1, 1, 1], "a different mode"), ([0.71 * W0, Z0, 1, 1, 1], None),
    ([1.41 * W0, Z0, 1, 1, 1], "a different mode"), ([1.39 * W0, Z0, 1, 1, 1], None),
    ([W0, Z0, 5.0, 0.2, 1], None), ([W0, Z0, 5.1, 1, 1], "5.1 is outside [1/5, 5]"),
    ([W0, Z0, 1, 0.19, 1], "0.19 is outside"), ([W0, Z0, 1, 1, 5.5], "5.5 is outside"),
    ([W0, Z0, 1.2, 3.0, 0.1], "0.1 is outside")])
def test_plausibility(th, bad) -> None:
    msg = KINDS["mode_participation"].plausibility(effect(th), flat(OMEGA))
    if bad is None:
        assert msg is None
    else:
        assert msg is not None and bad in msg


def test_plausibility_at_the_frequency_bounds() -> None:
    for w in (0.7 * W0, 1.4 * W0):
        eff = effect([w, Z0, 1, 1, 1])
        assert w / W0 in (0.7, 1.4)  # the premise: exactly at the bound
        assert KINDS["mode_participation"].plausibility(eff, flat(OMEGA)) is None


def test_evidence_text() -> None:
    ev = KINDS["mode_participation"].evidence(effect([305.0, Z0, 1.2, 0.8, 1.5]), flat(OMEGA))
    assert ev == ("mode 2 (second) of the model at 300 rad/s is excited and seen in other proportions "
                  "(inputs u1 x1, u2 x1.5; outputs y1 x1.2, y2 x0.8; relative to u1) at 305 rad/s: "
                  "the actuator or sensor location, or the mode shape, differs")


def _block(w: float, z: float) -> np.ndarray:
    return np.array([[-z * w, w * np.sqrt(1 - z * z)], [-w * np.sqrt(1 - z * z), -z * w]])


def _resp(A, B, C, s):
    return np.array([C @ np.linalg.solve(si * np.eye(A.shape[0]) - A, B) for si in s])


def _mode_residue(A2, B2, C2):
    """The upper pole and residue c b^T of a 2x2 block, from its own eigen-decomposition."""
    lam, V = np.linalg.eig(A2)
    k = int(np.argmax(lam.imag))
    W = np.linalg.inv(V)
    return lam[k], np.outer(C2 @ V[:, k], W[k, :] @ B2)


def test_realisation_moves_and_rescales_the_mode() -> None:
    rng = np.random.default_rng(5)
    A = np.zeros((4, 4))
    A[:2, :2] = _block(120.0, 0.05)
    A[2:, 2:] = _block(W0, Z0)
    B = rng.standard_normal((4, 2))
    C = rng.standard_normal((3, 4))
    outputs, inputs = ("y1", "y2", "y3"), ("u1", "u2")
    lam, R = _mode_residue(A[2:, 2:], B[2:], C[:, 2:])
    th = (320.0, 0.04, 1.3, 0.7, 1.6)  # beta y1, y2 (y3 not in the effect: 1), alpha u2 (u1 the gauge)
    eff = Effect("mode_participation", {"mode_index": 2}, th, {
        "lam": lam, "p": 2, "m": 2, "gauge": 0, "outputs": ("y1", "y2"), "inputs": ("u1", "u2")})
    Cn, Am, Bm, Cm = participation.realise(A, B, C, outputs, inputs, eff)
    Aa = np.block([[A, np.zeros((4, 2))], [np.zeros((2, 4)), Am]])
    Ba = np.vstack([B, Bm])
    Ca = np.hstack([Cn, Cm])
    s = 1j * OMEGA
    got = _resp(Aa, Ba, Ca, s)
    scale = np.outer([1.3, 0.7, 1.0], [1.0, 1.6])
    new = complex(-0.04 * 320.0, 320.0 * np.sqrt(1 - 0.04**2))
    want = _resp(A[:2, :2], B[:2], C[:, :2], s) + np.array([pair(scale * R, new, si) for si in s])
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-10 * np.abs(want).max())


def test_realisation_with_unit_ratios_and_the_model_pole_is_the_model() -> None:
    rng = np.random.default_rng(8)
    A = np.zeros((4, 4))
    A[:2, :2] = _block(W0, Z0)
    A[2:, 2:] = _block(700.0, 0.1)
    T = rng.standard_normal((4, 4)) + 3 * np.eye(4)
    A = T @ A @ np.linalg.inv(T)
    B = rng.standard_normal((4, 2))
    C = rng.standard_normal((2, 4))
    eff = Effect("mode_participation", {"mode_index": 1}, (W0, Z0, 1.0, 1.0, 1.0), {
        "lam": LAM, "p": 2, "m": 2, "gauge": 1, "outputs": ("y1", "y2"), "inputs": ("u1", "u2")})
    Cn, Am, Bm, Cm = participation.realise(A, B, C, ("y1", "y2"), ("u1", "u2"), eff)
    s = 1j * OMEGA
    got = _resp(A, B, Cn, s) + _resp(Am, Bm, Cm, s)
    np.testing.assert_allclose(got, _resp(A, B, C, s), rtol=1e-9, atol=1e-9 * np.abs(_resp(A, B, C, s)).max())
    # the projected C no longer sees the mode: its response has no resonance at W0
    lam, V = np.linalg.eig(A)
    k = int(np.argmin(np.abs(lam - LAM)))
    assert np.abs(Cn @ V[:, k]).max() < 1e-10 * np.abs(C @ V[:, k]).max()


def test_parameters_without_a_mode_name() -> None:
    eff = effect([W0, Z0, 1, 1, 1])
    del eff.data["mode_name"]
    assert KINDS["mode_participation"].parameters(eff, np.array(eff.theta))["mode"] == ""


def test_confidence_of_three_inputs_follows_theta_order() -> None:
    th = [W0, Z0, 1.0, 1.0, 1.1, 1.2]  # gauge u2: theta holds alpha u1 (index 4), alpha u3 (index 5)
    cov = np.diag([1.0, 1.0, 1.0, 1.0, 0.04, 0.09])
    out = KINDS["mode_participation"].confidence_from_cov(effect(th, gauge=1, m=3), cov)
    assert [list(d) for d in out["input_participation"]] == [["u1"], ["u3"]]
    assert out["input_participation"][0]["u1"]["std"] == pytest.approx(0.2, rel=1e-12)
    assert out["input_participation"][1]["u3"]["std"] == pytest.approx(0.3, rel=1e-12)
    assert out["input_participation"][1]["u3"]["ci95_high"] == pytest.approx(1.2 + 1.96 * 0.3, rel=1e-12)


def test_realisation_leaves_an_input_outside_the_effect_at_its_model_participation() -> None:
    """The model has a third input the measurement lacks: the moved mode keeps its residue there."""
    rng = np.random.default_rng(9)
    A = np.zeros((4, 4))
    A[:2, :2] = _block(120.0, 0.05)
    A[2:, 2:] = _block(W0, Z0)
    B = rng.standard_normal((4, 3))
    C = rng.standard_normal((2, 4))
    lam, R = _mode_residue(A[2:, 2:], B[2:], C[:, 2:])
    th = (W0, Z0, 1.3, 0.7, 1.6)
    eff = Effect("mode_participation", {"mode_index": 2}, th, {
        "lam": lam, "p": 2, "m": 2, "gauge": 0, "outputs": ("y1", "y2"), "inputs": ("u1", "u2")})
    Cn, Am, Bm, Cm = participation.realise(A, B, C, ("y1", "y2"), ("u1", "u2", "u3"), eff)
    s = 1j * OMEGA
    got = _resp(A, B, Cn, s) + _resp(Am, Bm, Cm, s)
    scale = np.outer([1.3, 0.7], [1.0, 1.6, 1.0])
    want = _resp(A[:2, :2], B[:2], C[:, :2], s) + np.array([pair(scale * R, lam, si) for si in s])
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-10 * np.abs(want).max())
