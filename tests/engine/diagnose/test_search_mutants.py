"""The greedy forward search (app/engine/diagnose/search.py) on small hand-built comparisons.

The measured data are the flat two-by-two resonance of ``_flat`` (or a single channel) with known
calibration errors and complex Gaussian noise of the stated level. Checked against the closed-form
least-squares gain, the chi-square ``2 sum |R / sigma|^2`` of the known effects, scipy's chi-square
tail for the likelihood-ratio p-values, the BIC penalty ``k ln(2 N)`` and direct fits by
``fit_effects``. The scoring and routing rules are checked on stand-in kinds where the real kinds
would need a model's modal data or a rig.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from app.engine.diagnose import search as sr
from app.engine.diagnose.base import (
    KINDS,
    Components,
    Effect,
    Fit,
    Kind,
    Parts,
    fit_effects,
    response_of,
)
from app.engine.diagnose.residual import NoiseLevel, Shared, chi_square
from tests.engine.diagnose._flat import flat

OMEGA = np.geomspace(50.0, 2000.0, 20)


def noise(rng, sigma):
    return sigma / np.sqrt(2.0) * (rng.standard_normal(sigma.shape) + 1j * rng.standard_normal(sigma.shape))


def measured(gains_in=None, gains_out=None, seed=0, noise_mult=1.0, omega=OMEGA):
    """The flat comparison with input and output gains applied to the model and noise added."""
    sh0 = flat(omega)
    f = np.ones(sh0.n, complex)
    for i, g in (gains_in or {}).items():
        f = np.where(sh0.in_idx == sh0.inputs.index(i), f * g, f)
    for o, g in (gains_out or {}).items():
        f = np.where(sh0.out_idx == sh0.outputs.index(o), f * g, f)
    rng = np.random.default_rng(seed)
    Gm = f * sh0.G0 + noise_mult * noise(rng, sh0.sigma)
    return flat(omega, Gm=Gm)


def ls_gain(sh, mask, G=None):
    G = sh.G0 if G is None else G
    w = 1.0 / sh.sigma[mask] ** 2
    return float(np.sum(w * (np.conj(G[mask]) * sh.Gm[mask]).real) / np.sum(w * np.abs(G[mask]) ** 2))


def one_channel(Gm_mult=1.3, seed=1, n=25):
    om = np.geomspace(50.0, 2000.0, n)
    G0 = 1e4 / ((1j * om) ** 2 + 30j * om + 300.0**2)
    sig = 1e-3 * np.abs(G0)
    rng = np.random.default_rng(seed)
    Gm = Gm_mult * G0 + noise(rng, sig)
    z = np.zeros(n, dtype=int)
    return Shared(1j * om, om, Gm, G0, z, z, z, z, (("y", "u"),), (None,), ("y",), ("u",), ((0, n),), 1.0,
                  NoiseLevel(sig, "std", float("inf")))


class FakeGain(Kind):
    """A stand-in kind: a gain on every point, plausible unless the test says otherwise."""

    def __init__(self, kind: str, refinable: bool = True, bad: str | None = None, jointly: bool = False):
        self.kind = kind
        self.refinable = refinable
        self.bad = bad
        if jointly:
            self.jointly_refinable = True

    def components(self, eff, theta, sh):
        return Components(out_mult=np.full(sh.n, theta[0], dtype=complex))

    def bounds(self, eff, sh):
        return np.array([-50.0]), np.array([50.0])

    def parameters(self, eff, theta):
        return {"g": float(theta[0])}

    def plausibility(self, eff, sh):
        return self.bad


# --- small helpers ---------------------------------------------------------------------------------------

def test_n_params_and_public() -> None:
    e = Effect("input_gain", {"input": "u2"}, (1.25,))
    assert sr._n_params(e) == 1 and sr._n_params(Effect("x", {}, (1.0, 2.0, 3.0))) == 3
    assert sr._public(e) == {"input": "u2", "gain": 1.25}


def test_store_cov_blocks_by_position() -> None:
    C = np.arange(36.0).reshape(6, 6)
    acc = [Effect("a", {}, (1.0,)), Effect("b", {}, (1.0, 2.0)), Effect("c", {}, (1.0, 2.0, 3.0))]
    cov: dict = {5: "keep"}
    sr._store_cov(cov, [0, 2], acc, Fit((), 0.0, C, True, ""))
    np.testing.assert_array_equal(cov[0], C[0:1, 0:1])
    np.testing.assert_array_equal(cov[2], C[1:4, 1:4])
    assert 1 not in cov and cov[5] == "keep"
    cov2: dict = {}
    sr._store_cov(cov2, [1, 2], acc, Fit((), 0.0, C, True, ""))
    np.testing.assert_array_equal(cov2[1], C[0:2, 0:2])
    np.testing.assert_array_equal(cov2[2], C[2:5, 2:5])
    cov3: dict = {}
    sr._store_cov(cov3, [0], acc, Fit((), 0.0, None, True, ""))
    assert cov3 == {}


def test_rejected_row_texts_and_nullable_figures() -> None:
    e = Effect("input_gain", {"input": "u1"}, (1.5,))
    r = {"effect": e, "delta": 3.25, "k": 1, "p": 0.0712, "score": -2.5, "implausible": None}
    row = sr._rejected_row(r, 2, 8, "not significant")
    assert row == {
        "kind": "input_gain", "parameters": {"input": "u1", "gain": 1.5}, "score": -2.5,
        "chi_square_improvement": 3.25, "n_params": 1, "p_value": 0.0712, "round": 3,
        "reason": ("not significant: chi-square improvement 3.25 on 1 parameter(s), p = 0.0712 "
                   "(needs < 0.00125), BIC score -2.5"),
    }
    assert isinstance(row["n_params"], int)
    r2 = dict(r, implausible="too big", score=float("inf"), p_level=float("nan"))
    row2 = sr._rejected_row(r2, 0, 1, "smaller score than x")
    assert row2["reason"] == "too big" and row2["score"] is None and row2["round"] == 1
    assert "level_dependence_p_value" in row2 and row2["level_dependence_p_value"] is None
    r3 = dict(r, p_level=0.25)
    row3 = sr._rejected_row(r3, 0, 1, "smaller score than x")
    assert row3["reason"] == "smaller score than x" and row3["level_dependence_p_value"] == 0.25
    assert "level_dependence_p_value" not in sr._rejected_row(r, 0, 1, None)
    assert sr._rejected_row(r, 0, 1, None)["reason"] is None


def test_jointly_refinable(monkeypatch) -> None:
    monkeypatch.setitem(KINDS, "fake_fixed", FakeGain("fake_fixed", refinable=False))
    monkeypatch.setitem(KINDS, "fake_rebuild", FakeGain("fake_rebuild", refinable=False, jointly=True))
    assert sr.jointly_refinable(Effect("input_gain", {"input": "u1"}, (1.0,)))
    assert not sr.jointly_refinable(Effect("fake_fixed", {}, (1.0,), {"add_at": 1}))
    assert not sr.jointly_refinable(Effect("fake_rebuild", {}, (1.0,)))
    assert sr.jointly_refinable(Effect("fake_rebuild", {}, (1.0,), {"add_at": 0}))


# --- candidates --------------------------------------------------------------------------------------------

def test_propose_all_real_kinds_on_two_inputs_and_outputs() -> None:
    sh = measured({"u1": 1.3})
    parts = Parts.identity(sh.n)
    allk = ["time_delay", "input_gain", "sensor_gain", "actuator_lag", "sensor_lag"]
    out = sr.propose_all(sh, parts, allk, [], None, None)
    labels = [e.label for e in out]
    assert labels == ["time_delay", "time_delay(input=u1)", "time_delay(input=u2)",
                      "input_gain(input=u1)", "input_gain(input=u2)",
                      "sensor_gain(output=y1)", "sensor_gain(output=y2)",
                      "actuator_lag(input=u1)", "actuator_lag(input=u2)",
                      "sensor_lag(output=y1)", "sensor_lag(output=y2)"]
    # the gain guesses are the closed-form least-squares gains
    assert out[3].theta[0] == pytest.approx(ls_gain(sh, sh.in_idx == 0), rel=1e-12)
    assert out[6].theta[0] == pytest.approx(ls_gain(sh, sh.out_idx == 1), rel=1e-12)
    # an accepted effect's label is not proposed again; the guesses are made on top of the parts given
    acc = [Effect("input_gain", {"input": "u1"}, (1.3,))]
    out2 = sr.propose_all(sh, Parts.identity(sh.n), ["input_gain", "sensor_gain"], acc, None, None)
    assert [e.label for e in out2] == ["input_gain(input=u2)", "sensor_gain(output=y1)", "sensor_gain(output=y2)"]
    only = sr.propose_all(sh, parts, ["sensor_lag"], [], None, None)
    assert [e.label for e in only] == ["sensor_lag(output=y1)", "sensor_lag(output=y2)"]
    assert sr.propose_all(sh, parts, ["actuator_lag"], [], None, None)[0].label == "actuator_lag(input=u1)"
    assert [e.label for e in sr.propose_all(sh, parts, ["input_gain"], [], None, None)] == \
        ["input_gain(input=u1)", "input_gain(input=u2)"]


def test_propose_all_one_input_has_one_delay() -> None:
    sh = one_channel()
    out = sr.propose_all(sh, Parts.identity(sh.n), ["time_delay"], [], None, None)
    assert [e.label for e in out] == ["time_delay"]


def test_propose_all_modal_physical_and_unmodelled_routing(monkeypatch) -> None:
    sh = measured({"u1": 1.3})
    calls: dict = {"unmod": [], "phys": 0}
    ctx: dict = {}

    def check(sh_, parts_, md_=None):
        # every proposer is handed the comparison, the current parts and the modal data
        assert sh_ is ctx["sh"] and parts_ is ctx["P"]
        assert md_ is None or md_ is ctx["md"]

    def cmodes(sh_, md_):
        assert sh_ is ctx["sh"] and md_ is ctx["md"]
        return [(0, 10), (1, 11), (2, 12)]

    def shift(sh_, parts_, md_, mi, k):
        check(sh_, parts_, md_)
        assert md_ is not None
        return Effect("mode_shift", {"mode_index": mi}, (float(k), 0.0))

    def particip(sh_, parts_, md_, mi, k):
        check(sh_, parts_, md_)
        assert md_ is not None
        return Effect("mode_participation", {"mode_index": mi}, (float(k),))

    def nonlin(sh_, parts_, md_, mi, k):
        check(sh_, parts_, md_)
        assert md_ is not None
        return Effect("nonlinearity", {"mode_index": mi}, (float(k),))

    monkeypatch.setattr(sr, "candidate_modes", cmodes)
    monkeypatch.setattr(sr, "propose_mode_shift", shift)
    monkeypatch.setattr(sr, "propose_participation", particip)
    monkeypatch.setattr(sr, "propose_nonlinearity", nonlin)

    def unmod(sh_, parts_, model_modes=None):
        check(sh_, parts_)
        calls["unmod"].append(model_modes)
        return [Effect("unmodeled_mode", {}, (1.0,))]

    def phys(sh_, parts_, accepted):
        check(sh_, parts_)
        assert accepted is ctx["acc"]
        calls["phys"] += 1
        return [Effect("parameter_error", {"parameter": "E"}, (1.0,))]

    monkeypatch.setattr(sr, "propose_unmodeled", unmod)
    md = {"omega_zeta": [(300.0, 0.05)]}
    P = Parts.identity(sh.n)
    allk = ["mode_shift", "mode_participation", "nonlinearity", "parameter_error", "unmodeled_mode"]
    ctx.update(sh=sh, P=P, md=md, acc=[])
    out = sr.propose_all(sh, P, allk, ctx["acc"], md, phys)
    # one level: no nonlinearity
    assert [e.label for e in out] == ["mode_shift(mode_index=0)", "mode_participation(mode_index=0)",
                                      "mode_shift(mode_index=1)", "mode_participation(mode_index=1)",
                                      "mode_shift(mode_index=2)", "mode_participation(mode_index=2)",
                                      "parameter_error(parameter=E)", "unmodeled_mode"]
    assert out[2].theta == (11.0, 0.0) and calls["unmod"] == [[(300.0, 0.05)]] and calls["phys"] == 1
    # two levels: the level-dependent mode too; a moved mode is not proposed again; a shifted mode
    # excludes the rig parameters; an accepted unmodelled mode does not stop another
    sh2 = Shared(sh.s, sh.omega_rad_s, sh.Gm, sh.G0, sh.out_idx, sh.in_idx, sh.chan_idx, sh.level_idx, sh.channels,
                 (1.0, 2.0), sh.outputs, sh.inputs, sh.segments, 1.0, sh.noise)
    ctx["sh"] = sh2
    for kind in ("mode_shift", "nonlinearity", "mode_participation"):
        acc = [Effect(kind, {"mode_index": 1}, (1.0,)), Effect("unmodeled_mode", {}, (2.0,))]
        ctx["acc"] = acc
        out2 = sr.propose_all(sh2, P, allk, acc, md, phys)
        assert [e.label for e in out2] == [
            "mode_shift(mode_index=0)", "mode_participation(mode_index=0)", "nonlinearity(mode_index=0)",
            "mode_shift(mode_index=2)", "mode_participation(mode_index=2)", "nonlinearity(mode_index=2)",
            "unmodeled_mode"]
    assert calls["phys"] == 1
    # a rebuilt rig excludes the model's own modes
    acc = [Effect("parameter_error", {"parameter": "k"}, (1.0,))]
    ctx["acc"] = acc
    out3 = sr.propose_all(sh2, P, allk, acc, md, phys)
    assert [e.label for e in out3] == ["parameter_error(parameter=E)", "unmodeled_mode"] and calls["phys"] == 2
    # each modal kind on its own
    assert [e.kind for e in sr.propose_all(sh2, P, ["nonlinearity"], [], md, None)] == ["nonlinearity"] * 3
    assert [e.kind for e in sr.propose_all(sh2, P, ["mode_participation"], [], md, None)] == ["mode_participation"] * 3
    assert [e.kind for e in sr.propose_all(sh2, P, ["mode_shift"], [], md, None)] == ["mode_shift"] * 3
    # no modal data: no modal kinds; the unmodelled-mode proposer gets no model modes
    calls["unmod"].clear()
    assert [e.kind for e in sr.propose_all(sh2, P, allk, [], None, None)] == ["unmodeled_mode"]
    assert calls["unmod"] == [None]
    assert sr.propose_all(sh2, P, ["parameter_error"], [], None, None) == []
    assert sr.propose_all(sh2, P, ["input_gain"], [], md, phys)[0].kind == "input_gain" and calls["phys"] == 2


# --- scoring --------------------------------------------------------------------------------------------

def test_score_likelihood_ratio_bic_and_plausibility(monkeypatch) -> None:
    monkeypatch.setitem(KINDS, "fake_bad", FakeGain("fake_bad", bad="not physical"))
    sh = one_channel()
    e1 = Effect("input_gain", {"input": "u"}, (1.3,))
    e2 = Effect("fake_bad", {}, (1.0, 2.0, 3.0))
    e3 = Effect("input_gain", {"input": "u"}, (7.0,))
    fits = [(e1, Fit((e1,), 40.0, None, True, "")), (e2, Fit((e2,), 80.0, None, True, "")),
            (e3, Fit((e3,), 120.0, None, True, ""))]
    rows = sr._score(fits, 100.0, 3.5, sh)
    assert [r["delta"] for r in rows] == [60.0, 20.0, -20.0]
    assert [r["k"] for r in rows] == [1, 3, 1]
    assert rows[0]["p"] == pytest.approx(stats.chi2.sf(60.0, 1), rel=1e-12)
    assert rows[1]["p"] == pytest.approx(stats.chi2.sf(20.0, 3), rel=1e-12)
    assert rows[2]["p"] == 1.0
    assert [r["score"] for r in rows] == [60.0 - 3.5, 20.0 - 10.5, -20.0 - 3.5]
    assert rows[0]["implausible"] is None and rows[1]["implausible"] == "not physical"
    assert "outside" in rows[2]["implausible"]
    assert rows[0]["effect"] is e1 and rows[0]["fit"] is fits[0][1]
    assert all("p_level" not in r for r in rows)


def test_score_level_dependence_against_the_linear_shift(monkeypatch) -> None:
    monkeypatch.setitem(KINDS, "mode_shift", FakeGain("mode_shift"))
    monkeypatch.setitem(KINDS, "nonlinearity", FakeGain("nonlinearity"))
    sh = one_channel()

    def fit(kind, mi, n, chi):
        e = Effect(kind, {"mode_index": mi}, tuple(1.0 for _ in range(n)))
        return e, Fit((e,), chi, None, True, "")

    fits = [fit("mode_shift", 0, 2, 50.0), fit("nonlinearity", 0, 4, 30.0),     # 20 on 2: significant
            fit("mode_shift", 1, 2, 50.0), fit("nonlinearity", 1, 4, 46.0),     # 4 on 2: not
            fit("nonlinearity", 2, 4, 10.0)]                                    # no shift of mode 2
    rows = sr._score(fits, 100.0, 1.0, sh)
    p0, p1 = stats.chi2.sf(20.0, 2), stats.chi2.sf(4.0, 2)
    assert rows[1]["p_level"] == pytest.approx(p0, rel=1e-12) and rows[1]["implausible"] is None
    assert rows[3]["p_level"] == pytest.approx(p1, rel=1e-12)
    assert rows[3]["implausible"] == f"the level dependence is not significant (p = {p1:.3g} against one linear shift)"
    assert "p_level" not in rows[4] and rows[4]["implausible"] is None
    assert "p_level" not in rows[0]
    # the Bonferroni divisor is the number of shifts tried: p0 = exp(-10) passes 0.01 / 2
    # but a p between 0.005 and 0.01 does not (delta 10 on 2 parameters: p = 0.0067)
    fits2 = [fit("mode_shift", 0, 2, 50.0), fit("nonlinearity", 0, 4, 40.0), fit("mode_shift", 1, 2, 50.0)]
    rows2 = sr._score(fits2, 100.0, 1.0, sh)
    assert 0.005 < rows2[1]["p_level"] < 0.01 and rows2[1]["implausible"] is not None
    rows3 = sr._score(fits2[:2], 100.0, 1.0, sh)
    assert rows3[1]["implausible"] is None
    # a worse level-dependent fit than the shift: p = 1
    fits4 = [fit("mode_shift", 0, 2, 50.0), fit("nonlinearity", 0, 3, 60.0)]
    rows4 = sr._score(fits4, 100.0, 1.0, sh)
    assert rows4[1]["p_level"] == 1.0
    # an implausible level-dependent mode keeps its own reason
    monkeypatch.setitem(KINDS, "nonlinearity", FakeGain("nonlinearity", bad="own reason"))
    rows5 = sr._score(fits2[:2], 100.0, 1.0, sh)
    assert rows5[1]["implausible"] == "own reason" and "p_level" not in rows5[1]


# --- fits of the candidates and the joint refit ----------------------------------------------------------

def test_fit_candidates_alone_and_with_the_accepted_effects(monkeypatch) -> None:
    sh = measured({"u1": 1.3}, {"y2": 0.8})
    cand = Effect("sensor_gain", {"output": "y2"}, (1.0,))
    # nothing accepted: a plain fit, the closed-form gain
    [(c, f)] = sr._fit_candidates([cand], [], sh)
    assert c is cand and f.others == ()
    assert f.effects[0].theta[0] == pytest.approx(ls_gain(sh, sh.out_idx == 1), rel=1e-6)
    # an accepted input gain held at a wrong 1.0 moves with the candidate: the joint optimum
    acc = [Effect("input_gain", {"input": "u1"}, (1.0,))]
    [(c2, f2)] = sr._fit_candidates([cand], acc, sh)
    joint = fit_effects([cand, acc[0]], [], sh)
    alone = fit_effects([cand], acc, sh)
    assert f2.chi_square == pytest.approx(joint.chi_square, rel=1e-6) and f2.chi_square < alone.chi_square
    assert f2.effects[0].theta[0] == pytest.approx(joint.effects[0].theta[0], rel=1e-6)
    assert len(f2.others) == 1 and f2.others[0].theta[0] == pytest.approx(joint.effects[1].theta[0], rel=1e-6)
    assert f2.covariance.shape == (1, 1)
    j0 = fit_effects([alone.effects[0], acc[0]], [], sh)
    assert f2.success is j0.success is True and f2.message == j0.message and f2.message
    np.testing.assert_allclose(f2.covariance, joint.covariance[:1, :1], rtol=1e-4)
    # an accepted effect already right: the joint fit is no better, the plain fit stays
    acc_ok = [Effect("input_gain", {"input": "u1"}, (ls_gain(sh, sh.in_idx == 0),))]
    [(_, f3)] = sr._fit_candidates([Effect("sensor_gain", {"output": "y1"}, (1.0,))], acc_ok, sh)
    assert f3.others == () or f3.chi_square <= fit_effects([Effect("sensor_gain", {"output": "y1"}, (1.0,))],
                                                           acc_ok, sh).chi_square
    # a kind fitted when proposed (not refinable): its chi-square as proposed, on top of the accepted
    monkeypatch.setitem(KINDS, "fake_fixed", FakeGain("fake_fixed", refinable=False))
    fx = Effect("fake_fixed", {}, (0.9,))
    fixed_acc = [Effect("fake_fixed", {}, (1.1,)), acc[0]]
    [(c4, f4)] = sr._fit_candidates([fx], fixed_acc, sh)
    assert c4 is fx and f4.effects == (fx,) and f4.covariance is None and f4.message == "fitted when proposed"
    assert f4.success is True
    both = sr._fit_candidates([fx, cand], fixed_acc, sh)
    assert [c for c, _ in both] == [fx, cand] and both[1][1].effects[0].kind == "sensor_gain"
    G = 0.9 * 1.1 * np.where(sh.in_idx == 0, 1.0, 1.0) * sh.G0
    assert f4.chi_square == pytest.approx(chi_square(sh.Gm - G, sh.sigma), rel=1e-12)
    # the non-refinable accepted effect is held fixed in the joint fit of a refinable candidate
    [(_, f5)] = sr._fit_candidates([cand], fixed_acc, sh)
    j5 = fit_effects([cand, acc[0]], [fixed_acc[0]], sh)
    assert f5.chi_square == pytest.approx(j5.chi_square, rel=1e-6) and len(f5.others) == 1


def test_joint_fit_without_rig_parameters(monkeypatch) -> None:
    monkeypatch.setitem(KINDS, "fake_fixed", FakeGain("fake_fixed", refinable=False))
    sh = measured({"u1": 1.3}, {"y2": 0.8})
    acc = [Effect("input_gain", {"input": "u1"}, (1.0,)), Effect("fake_fixed", {}, (1.0,)),
           Effect("sensor_gain", {"output": "y2"}, (1.0,))]
    cur, jf, idx = sr._joint_fit(acc, sh)
    assert idx == [0, 2] and cur[1] is acc[1]
    want = fit_effects([acc[0], acc[2]], [acc[1]], sh, max_nfev=300)
    assert jf.chi_square == pytest.approx(want.chi_square, rel=1e-9)
    assert cur[0].theta[0] == pytest.approx(want.effects[0].theta[0], rel=1e-9)
    assert cur[2].theta[0] == pytest.approx(want.effects[1].theta[0], rel=1e-9)
    assert cur[0].theta[0] == pytest.approx(1.3, rel=0.01) and cur[2].theta[0] == pytest.approx(0.8, rel=0.01)
    # the evaluation budget reaches the solver: one evaluation leaves the start in place
    cur1, jf1, _ = sr._joint_fit(acc, sh, max_nfev=1)
    assert cur1[0].theta[0] == pytest.approx(1.0, abs=1e-6) and jf1.chi_square > 10 * jf.chi_square


def test_accept_refits_jointly_and_stores_the_covariance() -> None:
    sh = measured({"u1": 1.3}, {"y2": 0.8})
    g1 = Effect("input_gain", {"input": "u1"}, (1.0,))
    cand = Effect("sensor_gain", {"output": "y2"}, (1.0,))
    [(_, f)] = sr._fit_candidates([cand], [g1], sh)
    rows = sr._score([(cand, f)], chi_square(sh.Gm - response_of([g1], sh), sh.sigma), np.log(2 * sh.n), sh)
    cov: dict = {0: "old"}
    acc, chi = sr._accept(rows[0], [g1], [g1], sh, cov)
    want = fit_effects([Effect("input_gain", {"input": "u1"}, (1.0,)), cand], [], sh)
    assert [e.label for e in acc] == ["input_gain(input=u1)", "sensor_gain(output=y2)"]
    assert chi == pytest.approx(want.chi_square, rel=1e-6)
    assert acc[0].theta[0] == pytest.approx(want.effects[0].theta[0], rel=1e-5)
    assert set(cov) == {0, 1} and cov[0].shape == (1, 1)
    np.testing.assert_allclose(cov[0], want.covariance[:1, :1], rtol=1e-3)
    np.testing.assert_allclose(cov[1], want.covariance[1:, 1:], rtol=1e-3)
    # the first effect alone: its covariance is the closed form 1 / (2 sum |G|^2 / sigma^2)
    sh1 = one_channel()
    c1 = Effect("input_gain", {"input": "u"}, (1.0,))
    [(_, f1)] = sr._fit_candidates([c1], [], sh1)
    r1 = sr._score([(c1, f1)], chi_square(sh1.Gm - sh1.G0, sh1.sigma), 1.0, sh1)[0]
    cov1: dict = {}
    a1, chi1 = sr._accept(r1, [], [], sh1, cov1)
    assert a1[0].theta[0] == pytest.approx(ls_gain(sh1, np.ones(sh1.n, bool)), rel=1e-6)
    assert float(cov1[0][0, 0]) == pytest.approx(1.0 / (2 * np.sum(np.abs(sh1.G0 / sh1.sigma) ** 2)), rel=1e-3)
    assert chi1 == pytest.approx(chi_square(sh1.Gm - a1[0].theta[0] * sh1.G0, sh1.sigma), rel=1e-9)


def test_accept_keeps_the_candidate_fit_when_the_refit_is_implausible(monkeypatch) -> None:
    # a stand-in kind that turns implausible once it moves: the joint refit is refused
    class Shy(FakeGain):
        def plausibility(self, eff, sh):
            return None if abs(eff.theta[0] - 1.0) < 1e-12 else "moved"

    monkeypatch.setitem(KINDS, "fake_shy", Shy("fake_shy"))
    sh = measured({"u1": 1.3})
    shy = Effect("fake_shy", {}, (1.0,))
    cand = Effect("input_gain", {"input": "u1"}, (1.0,))
    f = fit_effects([cand], [shy], sh)
    best = {"effect": f.effects[0], "fit": f, "delta": 1.0, "k": 1, "p": 0.0, "score": 1.0, "implausible": None}
    cov: dict = {}
    acc, chi = sr._accept(best, [shy], [], sh, cov)
    assert acc[0] is shy and acc[1] is f.effects[0] and chi == f.chi_square
    assert set(cov) == {1} and cov[1] is f.covariance


# --- the re-test after a joint refit ---------------------------------------------------------------------

def test_retest_drops_redundant_effects_least_significant_first() -> None:
    sh = measured({"u1": 1.3}, seed=3)
    g = Effect("input_gain", {"input": "u1"}, (1.3,))
    r1 = Effect("sensor_gain", {"output": "y1"}, (1.0,))
    r2 = Effect("sensor_gain", {"output": "y2"}, (1.0,))
    acc0, jf0, _ = sr._joint_fit([g, r1, r2], sh)
    steps = [sr.Step(e, 0.0, 0.0, 1, 0.0, 0.0) for e in acc0]
    penalty = float(np.log(2 * sh.n))
    # the first pass's p-values, by direct fits without each
    ps = []
    for j in (1, 2):
        others = [e for k, e in enumerate(acc0) if k != j]
        ps.append(stats.chi2.sf(max(fit_effects(others, [], sh, max_nfev=100).chi_square - jf0.chi_square, 0), 1))
    first = 1 if ps[0] > ps[1] else 2
    rejected: list = []
    dropped: list = []
    cov: dict = {}
    acc, chi = sr.retest(list(acc0), steps, sh, jf0.chi_square, penalty, cov, rejected, 4, dropped)
    assert [e.label for e in acc] == ["input_gain(input=u1)"] and len(steps) == 1 and steps[0].effect is acc0[0]
    assert [r["kind"] for r in rejected] == ["sensor_gain", "sensor_gain"] and dropped == rejected
    assert rejected[0]["parameters"]["output"] == acc0[first].target["output"]
    assert rejected[0]["p_value"] == pytest.approx(max(ps), rel=1e-3, abs=1e-9)
    for row in rejected:
        assert row["round"] == 5 and row["n_params"] == 1
        assert row["reason"].startswith("dropped after the joint refit: the other effects explain the data without it")
        assert row["score"] == pytest.approx(row["chi_square_improvement"] - penalty, rel=1e-12)
        assert row["p_value"] == pytest.approx(stats.chi2.sf(max(row["chi_square_improvement"], 0.0), 1), rel=1e-9)
    want = fit_effects([g], [], sh)
    assert chi == pytest.approx(want.chi_square, rel=1e-9)
    assert acc[0].theta[0] == pytest.approx(ls_gain(sh, sh.in_idx == 0), rel=1e-6)
    assert set(cov) == {0}
    assert float(cov[0][0, 0]) == pytest.approx(
        1.0 / (2 * np.sum(np.abs(sh.G0[sh.in_idx == 0] / sh.sigma[sh.in_idx == 0]) ** 2)), rel=1e-3)
    # without a list for the dropped rows
    acc2, _ = sr.retest(list(acc0), [sr.Step(e, 0, 0, 1, 0, 0) for e in acc0], sh, jf0.chi_square, penalty, {}, [], 0)
    assert len(acc2) == 1


def test_retest_keeps_needed_effects() -> None:
    sh = measured({"u1": 1.3}, {"y2": 0.8}, seed=4)
    acc0, jf0, _ = sr._joint_fit([Effect("input_gain", {"input": "u1"}, (1.2,)),
                                  Effect("sensor_gain", {"output": "y2"}, (0.9,))], sh)
    steps = [sr.Step(e, 0.0, 0.0, 1, 0.0, 0.0) for e in acc0]
    rejected: list = []
    cov = {0: "a", 1: "b"}
    acc, chi = sr.retest(list(acc0), steps, sh, jf0.chi_square, float(np.log(2 * sh.n)), cov, rejected, 0, [])
    assert acc == acc0 and chi == jf0.chi_square and rejected == [] and len(steps) == 2 and cov == {0: "a", 1: "b"}
    # one effect is never re-tested
    one, c1 = sr.retest([acc0[0]], steps[:1], sh, 123.0, 1.0, cov, rejected, 0, [])
    assert one == [acc0[0]] and c1 == 123.0


def test_retest_drops_on_the_bic_score_alone() -> None:
    # an effect significant by the likelihood ratio (p < 0.01) but not paying its BIC penalty
    sh = measured({"u1": 1.3}, seed=5)
    g = Effect("input_gain", {"input": "u1"}, (1.3,))
    r = Effect("sensor_gain", {"output": "y2"}, (1.0,))
    acc0, jf0, _ = sr._joint_fit([g, r], sh)
    delta = fit_effects([g], [], sh, max_nfev=100).chi_square - jf0.chi_square
    # a penalty between the cost and 0 decides: keep with penalty < delta, drop with penalty >= delta
    keep, _ = sr.retest(list(acc0), [sr.Step(e, 0, 0, 1, 0, 0) for e in acc0], sh, jf0.chi_square - 20.0,
                        -1e9, {}, [], 0)
    assert len(keep) == 2
    # chi_cur 20 lower: delta + 20 on 1 parameter is significant; a penalty above it drops it
    rej: list = []
    drop, _ = sr.retest(list(acc0), [sr.Step(e, 0, 0, 1, 0, 0) for e in acc0], sh, jf0.chi_square - 20.0,
                        delta + 20.0 + 1e-6, {}, rej, 0)
    assert len(drop) == 1 and rej[0]["kind"] in ("input_gain", "sensor_gain")
    rej2: list = []
    k2, _ = sr.retest(list(acc0), [sr.Step(e, 0, 0, 1, 0, 0) for e in acc0], sh, jf0.chi_square - 20.0,
                      delta + 20.0 - 1e-3, {}, rej2, 0)
    assert [e.label for e in k2] == [g.label, r.label] or rej2[0]["kind"] == "input_gain"


# --- the search ------------------------------------------------------------------------------------------

def test_search_finds_an_input_gain_and_stops_at_noise() -> None:
    sh = measured({"u1": 1.3}, seed=6)
    res = sr.search(sh, ["input_gain", "sensor_gain"])
    assert [e.label for e in res.accepted] == ["input_gain(input=u1)"]
    assert res.accepted[0].theta[0] == pytest.approx(ls_gain(sh, sh.in_idx == 0), rel=1e-6)
    assert res.stop_reason == "the residual is noise" and res.dropped == []
    st = res.steps[0]
    chi0 = chi_square(sh.Gm - sh.G0, sh.sigma)
    chi1 = chi_square(sh.Gm - response_of(res.accepted, sh), sh.sigma)
    assert st.chi_before == pytest.approx(chi0, rel=1e-12) and st.chi_after == pytest.approx(chi1, rel=1e-9)
    assert st.n_params == 1 and st.effect is res.accepted[0]
    assert st.p_value == pytest.approx(stats.chi2.sf(chi0 - chi1, 1), abs=1e-300)
    assert st.score == pytest.approx(chi0 - chi1 - np.log(2 * sh.n), rel=1e-9)
    assert st.equivalents == []
    # the three others, rejected in the first round with their scores
    assert sorted(r["parameters"].get("input", r["parameters"].get("output")) for r in res.rejected) == ["u2", "y1", "y2"]
    for r in res.rejected:
        assert r["round"] == 1 and r["reason"] == "smaller score than input_gain(input=u1)"
    assert set(res.covariance) == {0}
    assert float(res.covariance[0][0, 0]) == pytest.approx(
        1.0 / (2 * np.sum(np.abs(sh.G0[sh.in_idx == 0] / sh.sigma[sh.in_idx == 0]) ** 2)), rel=1e-3)


def test_search_two_effects_max_effects_and_the_final_test() -> None:
    sh = measured({"u1": 1.3}, {"y2": 0.7}, seed=7)
    res = sr.search(sh, ["input_gain", "sensor_gain"])
    assert sorted(e.label for e in res.accepted) == ["input_gain(input=u1)", "sensor_gain(output=y2)"]
    assert res.stop_reason == "the residual is noise"
    joint = fit_effects([Effect("input_gain", {"input": "u1"}, (1.0,)), Effect("sensor_gain", {"output": "y2"}, (1.0,))],
                        [], sh)
    got = {e.label: e.theta[0] for e in res.accepted}
    assert got["input_gain(input=u1)"] == pytest.approx(joint.effects[0].theta[0], rel=1e-5)
    assert got["sensor_gain(output=y2)"] == pytest.approx(joint.effects[1].theta[0], rel=1e-5)
    # the steps report the jointly refined values, in order, and their chi-squares chain
    assert [s.effect for s in res.steps] == res.accepted
    assert res.steps[1].chi_before == pytest.approx(res.steps[0].chi_after, rel=1e-9)
    assert res.steps[0].chi_before == pytest.approx(chi_square(sh.Gm - sh.G0, sh.sigma), rel=1e-12)
    assert res.steps[1].chi_after == pytest.approx(joint.chi_square, rel=1e-6)
    assert res.steps[0].score > 0 and res.steps[1].score > 0
    assert {r["round"] for r in res.rejected} == {1, 2}
    # two rounds allowed, both used: the final test says noise
    res2 = sr.search(sh, ["input_gain", "sensor_gain"], max_effects=2)
    assert len(res2.accepted) == 2 and res2.stop_reason == "the residual is noise"
    # one round: the budget is the reason
    res1 = sr.search(sh, ["input_gain", "sensor_gain"], max_effects=1)
    assert len(res1.accepted) == 1 and res1.stop_reason == "max_effects reached"
    assert res1.accepted[0].label == res.steps[0].effect.label
    # the alpha of the residual test is passed on: just above the final residual's smaller p-value the
    # residual is not noise and the budget is the reason
    from app.engine.diagnose.residual import residual_test

    t = residual_test(sh.Gm - response_of(res2.accepted, sh), sh)
    a = 1.001 * min(t.p_value, t.whiteness_p_value)
    res3 = sr.search(sh, ["input_gain", "sensor_gain"], max_effects=2, alpha=a)
    assert len(res3.accepted) == 2 and res3.stop_reason == "max_effects reached"
    res4 = sr.search(sh, ["input_gain", "sensor_gain"], max_effects=2, alpha=0.999 * min(t.p_value, t.whiteness_p_value))
    assert res4.stop_reason == "the residual is noise"


def test_search_nothing_to_find() -> None:
    sh = measured(seed=8)
    res = sr.search(sh, ["input_gain", "sensor_gain", "time_delay"])
    assert res.accepted == [] and res.steps == [] and res.rejected == [] and res.covariance == {}
    assert res.stop_reason == "the residual is noise"


def test_search_white_but_large_noise() -> None:
    sh = measured(seed=9, noise_mult=4.0)
    res = sr.search(sh, ["input_gain", "sensor_gain"])
    assert res.accepted == [] and res.rejected == []
    assert res.stop_reason == ("the residual is white (no structure left to explain) but larger than the "
                               "stated noise")


def test_search_no_candidate_and_no_significant_candidate() -> None:
    sh = measured({"u1": 1.3}, seed=10)
    res = sr.search(sh, ["mode_shift"])
    assert res.accepted == [] and res.stop_reason == "no candidate effect left"
    # only a delay is allowed: it cannot explain a gain
    res2 = sr.search(sh, ["time_delay"])
    assert res2.accepted == [] and res2.stop_reason == "no significant, plausible candidate left"
    assert len(res2.rejected) == 3
    for r in res2.rejected:
        assert r["round"] == 1 and (r["reason"].startswith("not significant: chi-square improvement")
                                    or r["reason"].startswith("tau ="))
        assert "needs < 0.00333" in r["reason"] or r["reason"].startswith("tau =")
    # implausible gains: rejected with the kind's reason
    sh7 = measured({"u1": 7.0, "u2": 7.0}, seed=11)
    res3 = sr.search(sh7, ["input_gain"])
    assert res3.accepted == [] and res3.stop_reason == "no significant, plausible candidate left"
    assert [r["reason"].startswith("gain 7") for r in res3.rejected] == [True, True]


def test_search_equivalent_explanations_on_one_channel() -> None:
    sh = one_channel()
    res = sr.search(sh, ["sensor_gain", "input_gain"])
    assert len(res.accepted) == 1
    other = ({"input_gain(input=u)", "sensor_gain(output=y)"} - {res.accepted[0].label}).pop()
    assert res.steps[0].equivalents == [other]
    assert res.accepted[0].theta[0] == pytest.approx(ls_gain(sh, np.ones(sh.n, bool)), rel=1e-6)
    assert res.rejected[0]["reason"] == f"smaller score than {res.accepted[0].label}"


def test_search_prefers_the_higher_score_and_breaks_ties_by_kind(monkeypatch) -> None:
    # two stand-in kinds with identical components: a tie, broken by the order of ALL_KINDS
    monkeypatch.setitem(KINDS, "sensor_gain", FakeGain("sensor_gain"))
    monkeypatch.setitem(KINDS, "input_gain", FakeGain("input_gain"))
    sh = one_channel()
    for allowed in (["sensor_gain", "input_gain"], ["input_gain", "sensor_gain"]):
        res = sr.search(sh, allowed)
        assert res.accepted[0].kind == "input_gain"


def test_search_nonlinearity_replaces_the_shift_of_its_mode(monkeypatch) -> None:
    """A level-dependent mode accepted over the same mode's shift: the shift's rejection says so."""

    class LevelGain(FakeGain):
        def components(self, eff, theta, sh):
            return Components(out_mult=np.where(sh.level_idx == 0, theta[0], theta[1]).astype(complex))

        def bounds(self, eff, sh):
            return np.array([-50.0, -50.0]), np.array([50.0, 50.0])

    monkeypatch.setitem(KINDS, "mode_shift", FakeGain("mode_shift"))
    monkeypatch.setitem(KINDS, "nonlinearity", LevelGain("nonlinearity"))
    monkeypatch.setattr(sr, "candidate_modes", lambda sh, md: [(3, 0)])
    monkeypatch.setattr(sr, "propose_mode_shift", lambda sh, parts, md, mi, k: Effect("mode_shift", {"mode_index": mi},
                                                                                       (1.0,)))
    monkeypatch.setattr(sr, "propose_nonlinearity",
                        lambda sh, parts, md, mi, k: Effect("nonlinearity", {"mode_index": mi}, (1.0, 1.0, 0.0, 0.0)))
    om = np.geomspace(50.0, 2000.0, 25)
    G = 1e4 / ((1j * om) ** 2 + 30j * om + 300.0**2)
    sig = 1e-3 * np.abs(np.concatenate([G, G]))
    rng = np.random.default_rng(12)
    Gm = np.concatenate([1.2 * G, 0.9 * G]) + noise(rng, sig)
    z = np.zeros(50, dtype=int)
    lev = np.repeat([0, 1], 25)
    sh = Shared(1j * np.tile(om, 2), np.tile(om, 2), Gm, np.concatenate([G, G]), z, z, z, lev, (("y", "u"),),
                (1.0, 2.0), ("y",), ("u",), ((0, 25), (25, 50)), 1.0, NoiseLevel(sig, "std", float("inf")))

    class LevelGain4(LevelGain):
        def bounds(self, eff, sh):
            return np.full(4, -50.0), np.full(4, 50.0)

    monkeypatch.setitem(KINDS, "nonlinearity", LevelGain4("nonlinearity"))
    res = sr.search(sh, ["mode_shift", "nonlinearity", "input_gain"], md={"omega_zeta": []}, max_effects=1)
    assert [e.kind for e in res.accepted] == ["nonlinearity"]
    by = {r["kind"]: r for r in res.rejected}
    assert set(by) == {"mode_shift", "input_gain"}
    assert by["mode_shift"]["reason"] == "the mode moves with the excitation level (reported as a nonlinearity)"
    # another kind (a plausible gain of about 1.05) is rejected on its score, not as the linear shift
    assert by["input_gain"]["reason"] == "smaller score than nonlinearity(mode_index=3)"


# --- the acceptance rule's thresholds, the tie-break and the bookkeeping ----------------------------------

def phase_bump_case(n, eps, seed):
    """One channel: a gain 1 + eps and a phase error j b(omega) G0 that no real gain can fit (its
    real part against G0 is zero), so the residual is never noise and only the gain is found."""
    om = np.geomspace(50.0, 2000.0, n)
    G0 = 1e4 / ((1j * om) ** 2 + 30j * om + 300.0**2)
    sig = 1e-3 * np.abs(G0)
    rng = np.random.default_rng(seed)
    b = 0.01 * np.sin(3 * np.log(om))
    Gm = (1 + eps) * G0 * (1 + 1j * b) + noise(rng, sig)
    z = np.zeros(n, dtype=int)
    sh = Shared(1j * om, om, Gm, G0, z, z, z, z, (("y", "u"),), (None,), ("y",), ("u",), ((0, n),), 1.0,
                NoiseLevel(sig, "std", float("inf")))
    g = ls_gain(sh, np.ones(n, bool))
    delta = chi_square(sh.Gm - sh.G0, sig) - chi_square(sh.Gm - g * sh.G0, sig)
    return sh, delta


def _find_case(n, eps, lo, hi):
    for seed in range(200):
        sh, delta = phase_bump_case(n, eps, seed)
        if lo < delta < hi:
            return sh, delta
    raise AssertionError("no case in the window")


def test_bonferroni_threshold_of_the_likelihood_ratio() -> None:
    # two candidates (input and sensor gain, the same on one channel): p must be below 0.01 / 2;
    # a gain with 0.005 < p < 0.02 and a positive BIC score (ln 50 = 3.9) is not accepted
    lo, hi = stats.chi2.isf(0.02, 1), stats.chi2.isf(0.005, 1)
    sh, delta = _find_case(25, 3.6e-4, lo + 0.05, hi - 0.05)
    assert delta - np.log(2 * sh.n) > 0
    res = sr.search(sh, ["input_gain", "sensor_gain"])
    assert res.accepted == [] and res.stop_reason == "no significant, plausible candidate left"
    assert all(r["reason"].startswith("not significant") and "needs < 0.005" in r["reason"] for r in res.rejected)
    sh2, delta2 = _find_case(25, 3.6e-4, hi + 0.5, hi + 20)
    res2 = sr.search(sh2, ["input_gain", "sensor_gain"])
    assert [e.kind for e in res2.accepted] == ["input_gain"]


def test_bic_threshold_binds_on_many_points() -> None:
    # 6000 points: ln(12000) = 9.39 exceeds the likelihood-ratio threshold (7.9), so the BIC score
    # decides; an improvement of 9.39 .. 10.39 has a score in (0, 1] and is accepted
    n = 6000
    pen = np.log(2 * n)
    sh, delta = _find_case(n, 2.87e-5, pen + 0.05, pen + 0.95)
    res = sr.search(sh, ["input_gain", "sensor_gain"], max_effects=1)
    assert [e.kind for e in res.accepted] == ["input_gain"] and 0 < res.steps[0].score < 1
    sh2, _ = _find_case(n, 2.6e-5, stats.chi2.isf(0.005, 1) + 0.2, pen - 0.2)
    res2 = sr.search(sh2, ["input_gain", "sensor_gain"], max_effects=1)
    assert res2.accepted == [] and res2.stop_reason == "no significant, plausible candidate left"


def test_search_passes_alpha_to_the_first_test() -> None:
    sh = measured(seed=8)
    from app.engine.diagnose.residual import residual_test

    t = residual_test(sh.Gm - sh.G0, sh)
    res = sr.search(sh, ["input_gain"], alpha=1.001 * min(t.p_value, t.whiteness_p_value))
    assert res.stop_reason != "the residual is noise"


def test_search_with_a_lag_uses_the_measured_band() -> None:
    sh0 = flat(OMEGA)
    lag = np.where(sh0.in_idx == 1, 1.0 / (1.0 + sh0.s / 800.0), 1.0)
    rng = np.random.default_rng(14)
    sh = flat(OMEGA, Gm=lag * sh0.G0 + noise(rng, sh0.sigma))
    res = sr.search(sh, ["actuator_lag", "input_gain"])
    assert [e.label for e in res.accepted] == ["actuator_lag(input=u2)"]
    assert np.exp(res.accepted[0].theta[0]) == pytest.approx(800.0, rel=1e-3)
    for r in res.rejected:
        assert r["reason"] == "smaller score than actuator_lag(input=u2)" or \
            r["reason"].endswith("above the measured band (2e+03 rad/s): not identifiable")


def test_rejected_reasons_for_candidates_with_the_best_ones_target() -> None:
    # a delay and a lag on the input whose gain is off: "smaller score", not the nonlinearity text
    sh = measured({"u1": 1.3}, seed=15)
    res = sr.search(sh, ["input_gain", "time_delay", "actuator_lag"], max_effects=1)
    assert res.accepted[0].label == "input_gain(input=u1)"
    same = [r for r in res.rejected if r["parameters"].get("input") == "u1"]
    assert len(same) == 2
    for r in same:
        assert r["reason"] is None or r["reason"] == "smaller score than input_gain(input=u1)" or \
            r["reason"].startswith(("tau =", "bandwidth"))
        assert r["reason"] != "the mode moves with the excitation level (reported as a nonlinearity)"


def test_tie_broken_by_the_order_of_kinds_not_of_proposal(monkeypatch) -> None:
    # a delay stand-in is proposed before the gains but comes after them in ALL_KINDS
    monkeypatch.setitem(KINDS, "time_delay", FakeGain("time_delay"))
    monkeypatch.setitem(KINDS, "input_gain", FakeGain("input_gain"))
    monkeypatch.setattr(sr, "propose_delays", lambda sh, parts, targets: [Effect("time_delay", {}, (1.0,))])
    monkeypatch.setattr(sr, "propose_gain", lambda sh, parts, kind, target: Effect(kind, dict(target), (1.0,)))
    sh = one_channel()
    res = sr.search(sh, ["time_delay", "input_gain"])
    assert res.accepted[0].kind == "input_gain"
    assert res.steps[0].equivalents == ["time_delay"]


def test_equivalence_tolerance(monkeypatch) -> None:
    """Two candidates are equivalent when their improvements differ by at most max(1e-4 |delta|, 1)."""

    class AllButLast(FakeGain):
        def components(self, eff, theta, sh):
            f = np.full(sh.n, theta[0], dtype=complex)
            f[-1] = 1.0
            return Components(out_mult=f)

    monkeypatch.setitem(KINDS, "input_gain", FakeGain("input_gain"))
    monkeypatch.setitem(KINDS, "sensor_gain", AllButLast("sensor_gain"))
    om = np.geomspace(50.0, 2000.0, 25)
    G0 = 1e4 / ((1j * om) ** 2 + 30j * om + 300.0**2)
    z = np.zeros(25, dtype=int)

    def case(eps, last_contrib):
        sig = 1e-3 * np.abs(G0)
        # the last point's weight set so that leaving it out costs last_contrib
        sig[-1] = abs(G0[-1]) * eps * np.sqrt(2.0 / last_contrib)
        sh = Shared(1j * om, om, (1 + eps) * G0, G0, z, z, z, z, (("y", "u"),), (None,), ("y",), ("u",),
                    ((0, 25),), 1.0, NoiseLevel(sig, "std", float("inf")))
        return sr.search(sh, ["input_gain", "sensor_gain"], max_effects=1)

    # |delta| about 0.09 * 2 * 24 * 1e6 = 4.3e6: the tolerance is 430, a difference of 100 is equivalent
    r1 = case(0.3, 100.0)
    assert r1.accepted[0].kind == "input_gain" and r1.steps[0].equivalents == ["sensor_gain(output=y)"]
    r1b = case(0.3, 1000.0)
    assert r1b.steps[0].equivalents == []
    # |delta| about 1e-4 * 4.8e7 = 4800: the tolerance is 1; a difference of 1.5 is not, 0.9 is
    r2 = case(0.01, 1.5)
    assert r2.steps[0].equivalents == []
    r3 = case(0.01, 0.9)
    assert r3.steps[0].equivalents == ["sensor_gain(output=y)"]


def test_search_hands_its_lists_to_the_retest(monkeypatch) -> None:
    seen = []
    real = sr.retest

    def spy(accepted, steps, sh, chi_cur, penalty, cov, rejected, rnd, dropped=None):
        seen.append((steps, cov, rejected, rnd, dropped, penalty))
        out = real(accepted, steps, sh, chi_cur, penalty, cov, rejected, rnd, dropped)
        dropped.append({"marker": rnd})
        return out

    monkeypatch.setattr(sr, "retest", spy)
    sh = measured({"u1": 1.3}, {"y2": 0.7}, seed=7)
    res = sr.search(sh, ["input_gain", "sensor_gain"])
    assert len(seen) == 2
    for k, (steps, cov, rejected, rnd, dropped, penalty) in enumerate(seen):
        assert steps is res.steps and cov is res.covariance and rejected is res.rejected and dropped is res.dropped
        assert rnd == k and penalty == pytest.approx(np.log(2 * sh.n))
    assert res.dropped == [{"marker": 0}, {"marker": 1}]


def test_new_steps_of_a_group_share_the_improvement() -> None:
    sh = measured({"u1": 1.3}, {"y2": 0.7}, seed=16)
    a = Effect("sensor_gain", {"output": "y1"}, (1.0,))
    b = Effect("input_gain", {"input": "u1"}, (1.3,))
    c = Effect("sensor_gain", {"output": "y2"}, (0.7,))
    chi = lambda effs: chi_square(sh.Gm - response_of(effs, sh), sh.sigma)  # noqa: E731
    best = {"k": 2, "p": 1e-9, "score": 5.0}
    steps = sr._new_steps([a, b, c], 1, chi([a]), chi([a, b, c]), best, ["x"], 2.5, sh)
    assert [s.effect for s in steps] == [b, c]
    assert steps[0].chi_before == chi([a]) and steps[0].chi_after == pytest.approx(chi([a, b]), rel=1e-12)
    assert steps[1].chi_before == pytest.approx(chi([a, b]), rel=1e-12) and steps[1].chi_after == chi([a, b, c])
    for s in steps:
        d = s.chi_before - s.chi_after
        assert s.n_params == 1 and s.score == pytest.approx(d - 2.5, rel=1e-12)
        assert s.p_value == pytest.approx(stats.chi2.sf(max(d, 0.0), 1), abs=1e-300)
        assert s.equivalents == []
    one = sr._new_steps([a, b], 1, 10.0, 4.0, best, ["x"], 2.5, sh)
    assert len(one) == 1 and one[0].effect is b and (one[0].chi_before, one[0].chi_after) == (10.0, 4.0)
    assert (one[0].n_params, one[0].p_value, one[0].score, one[0].equivalents) == (2, 1e-9, 5.0, ["x"])
    # a worse fit than before: p = 1
    worse = sr._new_steps([a, b, c], 1, chi([a]), chi([a]) + 1e9, best, [], 2.5, sh)
    assert worse[1].p_value == 1.0


def test_accept_keeps_the_moved_accepted_effects_when_the_refit_is_refused(monkeypatch) -> None:
    class Shy(FakeGain):
        def plausibility(self, eff, sh):
            return None if eff.theta[0] in (1.0, 1.1) else "moved"

    monkeypatch.setitem(KINDS, "fake_shy", Shy("fake_shy"))
    sh = measured({"u1": 1.3})
    old = Effect("fake_shy", {}, (1.0,))
    new = Effect("fake_shy", {}, (1.1,))
    cand = Effect("input_gain", {"input": "u1"}, (1.2,))
    f = Fit((cand,), 123.0, np.eye(1), True, "", (new,))
    best = {"effect": cand, "fit": f, "delta": 1.0, "k": 1, "p": 0.0, "score": 1.0, "implausible": None}
    acc, chi = sr._accept(best, [old], [old], sh, {})
    assert acc == [new, cand] and acc[0] is new and chi == 123.0
    # an accepted effect that did not move with the candidate stays as it was
    monkeypatch.setitem(KINDS, "fake_fixed", FakeGain("fake_fixed", refinable=False))
    fx = Effect("fake_fixed", {}, (1.1,))
    acc2, _ = sr._accept(best, [fx, old], [old], sh, {})
    assert acc2[0] is fx and acc2[1] is new and acc2[2] is cand


def test_search_with_a_physical_proposer_keeps_its_own_fit(monkeypatch) -> None:
    # a stand-in rig parameter: fitted when proposed (not refinable), jointly refinable once placed
    monkeypatch.setitem(KINDS, "parameter_error", FakeGain("parameter_error", refinable=False, jointly=True))
    sh = measured({"u1": 1.25, "u2": 1.25}, seed=17)
    seen = []

    def phys(sh_, parts, accepted):
        seen.append(list(accepted))
        return [Effect("parameter_error", {"parameter": "E"}, (1.25,), {"add_at": 0})]

    res = sr.search(sh, ["parameter_error"], physical=phys)
    assert [e.label for e in res.accepted] == ["parameter_error(parameter=E)"]
    assert res.accepted[0].theta == (1.25,)  # alone: at its own minimum, not refitted
    assert res.covariance == {0: None}
    assert res.steps[0].chi_after == pytest.approx(chi_square(sh.Gm - 1.25 * sh.G0, sh.sigma), rel=1e-12)
    assert res.stop_reason == "the residual is noise" and seen == [[]]


def test_accept_refuses_a_joint_refit_worse_than_the_candidates_fit(monkeypatch) -> None:
    sh = measured({"u1": 1.3}, {"y2": 0.8}, seed=18)
    g1 = Effect("input_gain", {"input": "u1"}, (1.3,))
    cand = Effect("sensor_gain", {"output": "y2"}, (0.8,))
    joint = fit_effects([g1, cand], [], sh)
    # the candidate's fit claimed 0.5 better than the joint optimum: the refit is refused
    f = Fit((cand,), joint.chi_square - 0.5, np.eye(1), True, "")
    best = {"effect": cand, "fit": f, "delta": 1.0, "k": 1, "p": 0.0, "score": 1.0, "implausible": None}
    cov: dict = {}
    acc, chi = sr._accept(best, [g1], [g1], sh, cov)
    assert acc == [g1, cand] and chi == joint.chi_square - 0.5 and cov == {1: f.covariance}
    # a stale covariance of a fixed (not refinable) effect is removed when the refit is kept
    monkeypatch.setitem(KINDS, "fake_fixed", FakeGain("fake_fixed", refinable=False))
    fx = Effect("fake_fixed", {}, (1.0,))
    f2 = fit_effects([cand], [fx, g1], sh)
    best2 = {"effect": f2.effects[0], "fit": f2, "delta": 1.0, "k": 1, "p": 0.0, "score": 1.0, "implausible": None}
    cov2: dict = {0: "stale", 1: "old"}
    acc2, _ = sr._accept(best2, [fx, g1], [g1], sh, cov2)
    assert [e.label for e in acc2] == ["fake_fixed", "input_gain(input=u1)", "sensor_gain(output=y2)"]
    assert set(cov2) == {1, 2} and not isinstance(cov2[1], str)


def test_store_cov_offsets_add_up() -> None:
    C = np.arange(49.0).reshape(7, 7)
    acc = [Effect("a", {}, (1.0, 2.0)), Effect("b", {}, (1.0,)), Effect("c", {}, (1.0, 2.0, 3.0))]
    cov: dict = {}
    sr._store_cov(cov, [0, 1, 2], acc, Fit((), 0.0, C, True, ""))
    np.testing.assert_array_equal(cov[0], C[0:2, 0:2])
    np.testing.assert_array_equal(cov[1], C[2:3, 2:3])
    np.testing.assert_array_equal(cov[2], C[3:6, 3:6])


def test_retest_a_redundant_effect_before_a_needed_one() -> None:
    sh = measured({"u1": 1.3}, seed=19)
    g = Effect("input_gain", {"input": "u1"}, (1.3,))
    r = Effect("sensor_gain", {"output": "y2"}, (1.0,))
    acc0, jf0, _ = sr._joint_fit([r, g], sh)
    rejected: list = []
    steps = [sr.Step(e, 0, 0, 1, 0, 0) for e in acc0]
    acc, chi = sr.retest(list(acc0), steps, sh, jf0.chi_square, float(np.log(2 * sh.n)), {}, rejected, 0, [])
    assert [e.label for e in acc] == ["input_gain(input=u1)"] and steps[0].effect is acc0[1]
    assert [x["kind"] for x in rejected] == ["sensor_gain"]
    # one redundant effect alone is never re-tested
    chi0 = chi_square(sh.Gm - sh.G0, sh.sigma)
    one, c1 = sr.retest([r], [sr.Step(r, 0, 0, 1, 0, 0)], sh, chi0, 1.0, {}, [], 0, [])
    assert one == [r] and c1 == chi0


def test_retest_ties_drop_the_first(monkeypatch) -> None:
    # a current chi-square above every refit: each removal "costs" nothing (p = 1 for all), the first
    # of the tied effects goes first; the needed gain survives the real re-tests that follow
    sh = measured({"u1": 1.3}, seed=20)
    g = Effect("input_gain", {"input": "u1"}, (1.3,))
    r1 = Effect("sensor_gain", {"output": "y1"}, (1.0,))
    r2 = Effect("sensor_gain", {"output": "y2"}, (1.0,))
    rejected: list = []
    acc, _ = sr.retest([r1, r2, g], [sr.Step(e, 0, 0, 1, 0, 0) for e in (r1, r2, g)], sh, 1e12,
                       float(np.log(2 * sh.n)), {}, rejected, 0, [])
    assert rejected[0]["parameters"] == {"output": "y1", "gain": 1.0} and rejected[0]["p_value"] == 1.0
    assert [e.label for e in acc] == ["input_gain(input=u1)"]


class FakeShift(FakeGain):
    def bounds(self, eff, sh):
        return np.array([-50.0, -50.0]), np.array([50.0, 50.0])

    def parameters(self, eff, theta):
        return {"g": float(theta[0]), "h": float(theta[1])}


class FakePart(FakeGain):
    """A stand-in participation: a gain with one extra ratio on every other point."""

    def components(self, eff, theta, sh):
        f = theta[0] * (1.0 + theta[2] * (np.arange(sh.n) % 2))
        return Components(out_mult=f.astype(complex))

    def bounds(self, eff, sh):
        return np.full(3, -50.0), np.full(3, 50.0)

    def parameters(self, eff, theta):
        return {"g": float(theta[0]), "h": float(theta[1]), "ratio": float(theta[2])}


MODE_DATA = {"lam": -1 + 300j, "Rpt": 1.0, "omega_model_rad_s": 300.0, "zeta_model": 0.05, "pole_index": 0,
             "mode_name": "m0", "other": 1}


def test_retest_turns_an_insignificant_participation_into_the_shift(monkeypatch) -> None:
    monkeypatch.setitem(KINDS, "mode_shift", FakeShift("mode_shift"))
    monkeypatch.setitem(KINDS, "mode_participation", FakePart("mode_participation"))
    sh0 = one_channel(1.0, seed=21)
    f = 1.3 / (1.0 + sh0.s / 800.0)
    sh = Shared(sh0.s, sh0.omega_rad_s, f * sh0.G0 + (sh0.Gm - sh0.G0), sh0.G0, sh0.out_idx, sh0.in_idx,
                sh0.chan_idx, sh0.level_idx, sh0.channels, sh0.levels, sh0.outputs, sh0.inputs, sh0.segments, 1.0,
                sh0.noise)
    lag = Effect("actuator_lag", {"input": "u"}, (np.log(700.0),))
    part = Effect("mode_participation", {"mode_index": 0}, (1.3, 0.0, 0.0), dict(MODE_DATA))
    acc0, jf0, _ = sr._joint_fit([lag, part], sh)
    steps = [sr.Step(e, 0, 0, len(e.theta), 0, 0) for e in acc0]
    rejected: list = []
    cov = {0: "old"}
    acc, chi = sr.retest(list(acc0), steps, sh, jf0.chi_square, float(np.log(2 * sh.n)), cov, rejected, 2, [])
    kinds = [e.kind for e in acc]
    assert "mode_shift" in kinds and "mode_participation" not in kinds
    shift = acc[kinds.index("mode_shift")]
    assert shift.target == {"mode_index": 0} and len(shift.theta) == 2
    assert shift.data == {k: MODE_DATA[k] for k in ("lam", "Rpt", "omega_model_rad_s", "zeta_model",
                                                       "pole_index", "mode_name")}
    row = rejected[0]
    assert row["kind"] == "mode_participation" and row["round"] == 3 and row["n_params"] == 3 and row["score"] is None
    assert row["parameters"] == {"g": pytest.approx(acc0[1].theta[0]), "h": pytest.approx(acc0[1].theta[1]),
                                 "ratio": pytest.approx(acc0[1].theta[2])}
    want = fit_effects([lag, Effect("mode_shift", {"mode_index": 0}, (acc0[1].theta[0], acc0[1].theta[1]))], [], sh,
                       max_nfev=300)
    assert row["chi_square_improvement"] == pytest.approx(want.chi_square - jf0.chi_square, rel=1e-3, abs=1e-6)
    p = stats.chi2.sf(max(row["chi_square_improvement"], 0.0), 1)
    assert row["p_value"] == pytest.approx(p, rel=1e-6)
    assert row["reason"] == (f"replaced by mode_shift of the same mode after the joint refit: its participation "
                             f"ratios are not significant (p = {p:.3g} on 1 parameter(s))")
    assert not any(isinstance(v, str) for v in cov.values()) and set(cov) == {0, 1}
    assert cov[1].shape == (2, 2) and cov[0].shape == (1, 1)
    assert len(acc) == 2 and [s.n_params for s in steps] == [1, 2]
    assert chi == pytest.approx(want.chi_square, rel=1e-6)


def test_retest_keeps_a_significant_participation(monkeypatch) -> None:
    monkeypatch.setitem(KINDS, "mode_shift", FakeShift("mode_shift"))
    monkeypatch.setitem(KINDS, "mode_participation", FakePart("mode_participation"))
    sh0 = one_channel(1.0, seed=22)
    f = 1.3 * (1 + 0.2 * (np.arange(sh0.n) % 2))
    sh = Shared(sh0.s, sh0.omega_rad_s, f * sh0.G0 + (sh0.Gm - sh0.G0), sh0.G0, sh0.out_idx, sh0.in_idx,
                sh0.chan_idx, sh0.level_idx, sh0.channels, sh0.levels, sh0.outputs, sh0.inputs, sh0.segments, 1.0,
                sh0.noise)
    part = Effect("mode_participation", {"mode_index": 0}, (1.3, 0.0, 0.2), dict(MODE_DATA))
    acc0, jf0, _ = sr._joint_fit([part], sh)
    rejected: list = []
    acc, chi = sr.retest(list(acc0), [sr.Step(acc0[0], 0, 0, 3, 0, 0)], sh, jf0.chi_square, 1.0, {}, rejected, 0, [])
    assert [e.kind for e in acc] == ["mode_participation"] and rejected == [] and chi == jf0.chi_square
