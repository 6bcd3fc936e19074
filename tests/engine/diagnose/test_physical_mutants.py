"""Physical parameter errors (app/engine/diagnose/physical.py) on the small 42-state rig of tests.helpers.

The measured data are made here: the rig rebuilt with a known parameter changed (aluminium's
modulus, the actuator's damping gain), its response by python-control (diagnose_cases), complex
noise of 1 % and the measurement in mm (factor 1000 against the model's m). The fitted values are
checked against the truth within their stated intervals, the rebuilt responses against direct
rebuilds, the chi-square minimum against a scan of rebuilt rigs, the std against the Fisher
information from central differences of rebuilds, the kind's figures and texts against their
definitions.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from app.engine.core.fdata import FrequencyData
from app.engine.diagnose import physical as ph
from app.engine.diagnose.base import Effect, Parts
from app.engine.diagnose.residual import build_shared
from app.engine.structure.rig import RigDescription, build_rig, get_parameter, with_parameters
from tests.engine.diagnose.diagnose_cases import channel_matrix, noisy
from tests.helpers import small_rig_doc

AL, STEEL = "materials.al.E_Pa", "materials.steel.E_Pa"
KS, KP, KD = "actuators[0].ks_N_per_m", "actuators[0].kp_N_per_m", "actuators[0].kd_Ns_per_m"
OMEGA = np.geomspace(50.0, 4000.0, 80)
CH = (("y_a", "u"), ("y_t", "u"), ("y_a", "w"), ("y_t", "w"))
MM = {"length": "mm", "force": "N", "time": "s"}


@pytest.fixture(scope="module")
def rig() -> RigDescription:
    return RigDescription.from_dict(small_rig_doc())


@pytest.fixture(scope="module")
def model(rig):
    return build_rig(rig).model


def measured(rig, changes, seed=1):
    true = build_rig(with_parameters(rig, changes)).model
    G = channel_matrix(true, OMEGA, CH)
    Gm, sig = noisy(G, np.random.default_rng(seed), rel=0.01)
    return FrequencyData(OMEGA, CH, 1e3 * Gm, std=1e3 * sig, units=MM)


#: the parameters the proposal tests move (the steel's modulus hardly moves the measured modes)
PATHS = [AL, KS, KP, KD]


def setup(rig, model, changes, seed=1):
    fd = measured(rig, changes, seed)
    sh = build_shared(model, [fd])
    prop = ph.proposer(rig, model, [fd], sh, parameters=PATHS)
    return fd, sh, prop


def rebuilt_flat(rig, values, sh) -> np.ndarray:
    """The rig rebuilt with ``values`` at the flat points, measurement units (python-control)."""
    m = build_rig(with_parameters(rig, values)).model
    G = channel_matrix(m, OMEGA, sh.channels)
    return 1e3 * G.reshape(-1)


def chi(sh, G) -> float:
    r = (sh.Gm - G) / sh.sigma
    return float(2.0 * np.sum(r.real**2 + r.imag**2))


@pytest.fixture(scope="module")
def al_setup(rig, model):
    """The comparison and the proposer (no proposal run: cheap)."""
    return setup(rig, model, {AL: 7.35e10})


@pytest.fixture(scope="module")
def al_case(al_setup):
    fd, sh, prop = al_setup
    return fd, sh, prop, prop(sh, Parts.identity(sh.n), [])


@pytest.fixture(scope="module")
def two_setup(rig, model):
    return setup(rig, model, {AL: 7.35e10, KD: 45.0})


@pytest.fixture(scope="module")
def two_case(two_setup):
    fd, sh, prop = two_setup
    return fd, sh, prop, prop(sh, Parts.identity(sh.n), [])


# --------------------------------------------------------------------------------------------
# the kind


def pe(value, v0=10.0, **data) -> Effect:
    return Effect("parameter_error", {"parameter": "p.x"}, (float(value),), {"initial_value": v0, **data})


def test_components_use_the_rebuild_at_a_moved_value_only() -> None:
    k = ph.ParameterError()
    add = np.array([1.0 + 2.0j, 3.0])
    e = pe(12.0, add=add, add_at=lambda x: np.array([x, -x], dtype=complex))
    assert k.components(e, np.array([12.0]), None).add is add
    np.testing.assert_array_equal(k.components(e, np.array([13.0]), None).add, [13.0, -13.0])
    assert k.components(pe(12.0, add=add), np.array([13.0]), None).add is add  # no add_at
    g = Effect("parameter_error", {"parameter": "a + b"}, (1.0, 2.0), {"add": add, "add_at": lambda x: 0 * add})
    assert k.components(g, np.array([1.5, 2.0]), None).add is add  # a group: its joint response
    assert k.diff_step(e) == 1e-5 and k.kind == "parameter_error" and k.refinable is False
    assert k.jointly_refinable is True


def test_bounds_a_factor_two_either_way() -> None:
    k = ph.ParameterError()
    lo, hi = k.bounds(pe(12.0, v0=10.0), None)
    np.testing.assert_allclose(lo, [5.0])
    np.testing.assert_allclose(hi, [20.0])
    grp = Effect("parameter_error", {"parameter": "a + b"}, (1.0, 2.0),
                 {"members": [pe(1.0, v0=4.0), pe(2.0, v0=6.0)], "add": None})
    lo, hi = k.bounds(grp, None)
    np.testing.assert_allclose(lo, [2.0, 3.0])
    np.testing.assert_allclose(hi, [8.0, 12.0])


def test_parameters_single_confounded_and_group() -> None:
    k = ph.ParameterError()
    p = k.parameters(pe(12.0, v0=10.0), np.array([12.0]))
    assert p == {"parameter": "p.x", "value": 12.0, "initial_value": 10.0, "relative_change": pytest.approx(0.2)}
    conf = [("q.a", -0.999, -1.0, 3.0), ("q.b", 0.998, 0.5, 8.0)]
    p = k.parameters(pe(12.0, v0=10.0, confounded=conf), np.array([12.0]))
    assert p["unique"] is False
    assert p["confounded_with"] == [{"parameter": "q.a", "correlation": -0.999, "coefficient": -1.0},
                                    {"parameter": "q.b", "correlation": 0.998, "coefficient": 0.5}]
    assert p["combination"] == "p.x -1 * q.a +0.5 * q.b"
    assert p["combination_value"] == pytest.approx(12.0 - 3.0 + 4.0)
    assert p["combination_initial_value"] == pytest.approx(10.0 - 3.0 + 4.0)
    m1 = Effect("parameter_error", {"parameter": "a"}, (3.0,), {"initial_value": 2.0})
    m2 = Effect("parameter_error", {"parameter": "b"}, (5.0,), {"initial_value": 4.0, "confounded": conf})
    g = Effect("parameter_error", {"parameter": "a + b"}, (3.0, 5.0), {"members": [m1, m2]})
    p = k.parameters(g, np.array([3.0, 5.0]))
    assert p["parameter"] == "a + b"
    assert p["members"] == [{"parameter": "a", "value": 3.0, "initial_value": 2.0, "relative_change": 0.5},
                            {"parameter": "b", "value": 5.0, "initial_value": 4.0, "relative_change": 0.25}]


def test_confidence_from_the_std() -> None:
    k = ph.ParameterError()
    c = k.confidence(pe(12.0, v0=10.0, std=0.5))
    assert c["value"] == pytest.approx({"std": 0.5, "ci95_low": 12.0 - 0.98, "ci95_high": 12.0 + 0.98})
    assert c["relative_change"] == pytest.approx({"std": 0.05, "ci95_low": (12.0 - 0.98) / 10 - 1,
                                                  "ci95_high": (12.0 + 0.98) / 10 - 1})
    assert "combination_value" not in c
    c = k.confidence(pe(12.0, v0=10.0, std=0.5, confounded=[("q", -1.0, -1.0, 3.0)]))
    assert c["combination_value"] == pytest.approx({"std": 0.5, "ci95_low": 9.0 - 0.98, "ci95_high": 9.0 + 0.98})
    assert k.confidence(pe(12.0, std=None)) == {} and k.confidence(pe(12.0, std=float("nan"))) == {}
    assert k.confidence(pe(12.0)) == {}
    assert k.confidence(pe(12.0, std=0.5, jointly_refined=True)) is None
    assert k.confidence(Effect("parameter_error", {"parameter": "a + b"}, (1.0, 2.0), {"members": []})) is None


@pytest.mark.parametrize("value, ok", [(10.0, True), (19.9, True), (5.05, True), (20.0, False), (5.0, False),
                                       (20.5, False), (4.9, False)])
def test_plausibility_within_a_factor_two(value, ok) -> None:
    k = ph.ParameterError()
    got = k.plausibility(pe(value, v0=10.0), None)
    assert (got is None) == ok
    if not ok:
        assert got.startswith("p.x would have to change by a factor") and f"{value / 10:.3g}" in got


def test_plausibility_of_a_group_checks_every_member() -> None:
    k = ph.ParameterError()
    g = Effect("parameter_error", {"parameter": "a + b"}, (1.0, 30.0),
               {"members": [pe(11.0), Effect("parameter_error", {"parameter": "b"}, (30.0,), {"initial_value": 10.0})]})
    assert k.plausibility(g, None).startswith("b would have to change by a factor 3")


def test_evidence_texts() -> None:
    k = ph.ParameterError()
    t = k.evidence(pe(12.0, v0=10.0), None)
    assert t == ("rebuilding the rig with p.x = 12 (was 10, +20 %) moves its modes to where the measurement has them")
    t = k.evidence(pe(12.0, v0=10.0, fitted_with=["q.a", "q.b"],
                      confounded=[("q.c", -1.0, -1.0, 3.0), ("q.d", 0.999, 2.0, 1.0)]), None)
    assert t == ("rebuilding the rig with p.x = 12 (was 10, +20 %) moves its modes to where the measurement has them"
                 " (fitted jointly with q.a, q.b); confounded with q.c, q.d: the data determine only "
                 "p.x -1 * q.c +2 * q.d = 11 (was 9); the value shown holds with the others at their model values")


def test_default_parameters_are_the_moduli_stiffnesses_and_gains(rig) -> None:
    assert ph.default_parameters(rig) == [STEEL, AL, KS, KP, KD]
    doc = small_rig_doc()
    doc["actuators"][0]["kd_Ns_per_m"] = 0.0  # no damping gain: nothing to move
    assert ph.default_parameters(RigDescription.from_dict(doc)) == [STEEL, AL, KS, KP]

    class Desc:  # a description as a plain document: missing keys, small, boolean and text values
        def __init__(self, d):
            self.d = d

        def to_dict(self):
            return self.d

    assert ph.default_parameters(Desc({})) == []
    assert ph.default_parameters(Desc({"materials": {"x": {"E_Pa": 1.0}, "y": {"rho": 2.0}}})) == ["materials.x.E_Pa"]
    acts = [{"ks_N_per_m": 0.5, "kp_N_per_m": True, "kd_Ns_per_m": "30"}, {"kp_N_per_m": 2, "kd_Ns_per_m": -1.0}]
    assert ph.default_parameters(Desc({"actuators": acts})) == ["actuators[0].ks_N_per_m", "actuators[1].kp_N_per_m"]


# --------------------------------------------------------------------------------------------
# rebuilt responses, telescoping, linearisation


def test_rig_responses_against_direct_rebuilds(rig, model, al_setup) -> None:
    fd, sh, prop = al_setup
    rr = prop.rr
    assert rr.response({}) is sh.G0 and rr.response({AL: 7e10}) is sh.G0  # at the model's value: no change
    got = rr.response({AL: 7.2e10, KD: 40.0})
    want = rebuilt_flat(rig, {AL: 7.2e10, KD: 40.0}, sh)
    np.testing.assert_allclose(got, want, rtol=1e-7, atol=1e-9 * np.abs(want).max())
    np.testing.assert_array_equal(rr.model({KD: 40.0, AL: 7.2e10}).A, build_rig(with_parameters(rig, {AL: 7.2e10, KD: 40.0})).model.A)
    assert rr.response({KD: 40.0, AL: 7.2e10}) is got  # the cache, keyed by sorted values
    assert rr.description({}) is rig
    assert get_parameter(rr.description({KD: 40.0}), KD) == 40.0
    assert rr.initial == {p: float(get_parameter(rig, p)) for p in PATHS}
    assert rr.factor == 1e3


def test_rig_responses_cache_is_bounded(rig, al_setup) -> None:
    fd, sh, _ = al_setup
    rr = ph.RigResponses(rig, [fd], list(sh.channels), sh.factor, sh.G0, {KD: 30.0})
    for k in range(66):
        rr.response({KD: 30.0 + k + 1})
    assert len(rr._cache) <= 65
    assert len(rr._cache) >= 1


def _accepted(prop, values):
    return [Effect("parameter_error", {"parameter": p}, (v,), {"rig": prop.rr, "initial_value": prop.rr.initial[p],
                                                             "add": None}) for p, v in values.items()]


def test_settle_telescopes_in_acceptance_order(al_setup) -> None:
    _, sh, prop = al_setup
    rr = prop.rr
    other = Effect("input_gain", {"input": "u"}, (1.1,))
    group = Effect("parameter_error", {"parameter": "a + b"}, (1.0, 2.0), {"members": [], "add": None})
    effs = [_accepted(prop, {AL: 7.3e10})[0], other, group, _accepted(prop, {KD: 40.0})[0]]
    assert ph.parameter_values(effs) == {AL: 7.3e10, KD: 40.0}
    out = ph.settle_parameter_errors(effs)
    assert out[1] is other and out[2] is group
    np.testing.assert_allclose(out[0].data["add"], rr.response({AL: 7.3e10}) - sh.G0, rtol=1e-12)
    np.testing.assert_allclose(out[3].data["add"], rr.response({AL: 7.3e10, KD: 40.0}) - rr.response({AL: 7.3e10}))
    np.testing.assert_allclose(out[0].data["add"] + out[3].data["add"], rr.response({AL: 7.3e10, KD: 40.0}) - sh.G0,
                               rtol=1e-12, atol=1e-12 * np.abs(sh.G0).max())
    np.testing.assert_allclose(out[3].data["add_at"](35.0), rr.response({AL: 7.3e10, KD: 35.0}) - rr.response({AL: 7.3e10}))
    np.testing.assert_allclose(out[0].data["add_at"](7.1e10), rr.response({AL: 7.1e10}) - sh.G0)
    assert out[3].data["initial_value"] == 30.0


def test_linearise_about_all_of_them(al_setup) -> None:
    _, sh, prop = al_setup
    rr = prop.rr
    other = Effect("input_gain", {"input": "u"}, (1.1,))
    group = Effect("parameter_error", {"parameter": "a + b"}, (1.0, 2.0), {"members": [], "add": None})
    effs = [_accepted(prop, {AL: 7.3e10})[0], other, _accepted(prop, {KD: 40.0})[0], group]
    out = ph.linearise_parameter_errors(effs)
    assert out[1] is other and out[3] is group and len(out) == 4
    vals = {AL: 7.3e10, KD: 40.0}
    for e, before in ((out[0], {}), (out[2], {AL: 7.3e10})):
        assert e.kind == "parameter_error" and e.data["rig"] is rr
        path, v = e.target["parameter"], float(e.theta[0])
        h = 1e-4 * v
        lin = e.data["add_at"]
        np.testing.assert_allclose(lin(v), rr.response(vals) - rr.response(before) if path == KD else
                                   rr.response({AL: 7.3e10}) - sh.G0, rtol=1e-10, atol=1e-12 * np.abs(sh.G0).max())
        # through the rebuild with *all* of them at v + h, and linear beyond
        a0 = lin(v)
        np.testing.assert_allclose(lin(v + h) - a0, rr.response({**vals, path: v + h}) - rr.response(vals),
                                   rtol=1e-8, atol=1e-12 * np.abs(sh.G0).max())
        np.testing.assert_allclose(lin(v - 3 * h) - a0, -3 * (lin(v + h) - a0), rtol=1e-9,
                                   atol=1e-12 * np.abs(sh.G0).max())


def test_mark_jointly_refined_and_rebuilt_model(rig, al_setup) -> None:
    _, _, prop = al_setup
    other = Effect("input_gain", {"input": "u"}, (1.1,))
    assert ph.mark_jointly_refined(other) is other
    e = ph.mark_jointly_refined(_accepted(prop, {AL: 7.3e10})[0])
    assert e.data["jointly_refined"] is True and e.theta == (7.3e10,) and e.data["initial_value"] == 7e10
    assert e.kind == "parameter_error" and e.target == {"parameter": AL}
    assert ph.rebuilt_model([other]) is None
    group = Effect("parameter_error", {"parameter": "a + b"}, (1.0, 2.0), {"members": [], "add": None})
    assert ph.rebuilt_model([group]) is None  # a group carries no rig of its own
    m1 = ph.rebuilt_model([group] + _accepted(prop, {KD: 40.0}))
    np.testing.assert_array_equal(m1.A, build_rig(with_parameters(rig, {KD: 40.0})).model.A)
    m = ph.rebuilt_model([other] + _accepted(prop, {AL: 7.3e10, KD: 40.0}))
    np.testing.assert_array_equal(m.A, build_rig(with_parameters(rig, {AL: 7.3e10, KD: 40.0})).model.A)


# --------------------------------------------------------------------------------------------
# the proposer


def test_proposer_refuses_a_model_that_is_not_the_rigs_build(rig, model) -> None:
    fd = measured(rig, {})
    for rel, ok in ((3e-6, False), (1e-8, True)):
        other = type(model).from_arrays(model.A, model.B, model.C * (1.0 + rel), model.D, model.inputs,
                                        model.outputs, model.units, model.states)
        sh = build_shared(other, [fd])
        got = ph.proposer(rig, other, [fd], sh)
        assert (got is not None) == ok
        if not ok:
            assert sh.extra["parameter_error_note"] == ("the model is not the rig's FE build; parameter_error "
                                                        "was not tried")
        else:
            assert "parameter_error_note" not in sh.extra


def test_proposer_build_check_is_relative(rig, model) -> None:
    """The same near-build check in um (a factor 1e6 against the model's m): relative to the response."""
    fd0 = measured(rig, {})
    fd = FrequencyData(fd0.omega_rad_s, fd0.channels, 1e3 * fd0.response, std=1e3 * fd0.std,
                       units={"length": "um", "force": "N", "time": "s"})
    for rel, ok in ((3e-6, False), (1e-8, True)):
        other = type(model).from_arrays(model.A, model.B, model.C * (1.0 + rel), model.D, model.inputs,
                                        model.outputs, model.units, model.states)
        sh = build_shared(other, [fd])
        assert sh.factor == 1e6
        assert (ph.proposer(rig, other, [fd], sh, parameters=[KD]) is not None) == ok


def test_proposer_paths(rig, model) -> None:
    fd = measured(rig, {})
    sh = build_shared(model, [fd])
    p = ph.proposer(rig, model, [fd], sh, parameters=[KD, AL, KD])
    assert p.paths == [KD, AL] and p.rr.initial == {KD: 30.0, AL: 7e10} and p.model is model
    assert p.rr.channels == list(sh.channels) and p.rr.G0 is sh.G0 and p.rr.factor == 1e3
    assert ph.proposer(rig, model, [fd], sh).paths == [STEEL, AL, KS, KP, KD]
    assert p(sh, Parts.identity(sh.n), _accepted(p, {KD: 31.0, AL: 7.1e10})) == []  # nothing free


def test_weighted_and_multiple_correlation() -> None:
    from tests.engine.diagnose._flat import flat

    sh = flat(np.geomspace(100.0, 1000.0, 5))
    rng = np.random.default_rng(3)
    dG = rng.standard_normal(sh.n) + 1j * rng.standard_normal(sh.n)
    parts = Parts(rng.standard_normal(sh.n) + 0j, 2.0 + 1j * rng.standard_normal(sh.n), np.zeros(sh.n, complex))
    got = ph._weighted(sh, parts, dG)
    r = parts.out_mult * dG * parts.in_mult / sh.sigma
    np.testing.assert_allclose(got, np.sqrt(2) * np.r_[r.real, r.imag], rtol=1e-14)
    a, b = rng.standard_normal(6), rng.standard_normal(6)
    assert ph._multiple_correlation(2 * a - b, [a, b]) == pytest.approx(1.0, rel=1e-12)
    assert ph._multiple_correlation(a, []) == 0.0 and ph._multiple_correlation(0 * a, [a]) == 0.0
    e1, e2 = np.eye(6)[0], np.eye(6)[1]
    assert ph._multiple_correlation(3 * e1 + 4 * e2, [e1]) == pytest.approx(0.6, rel=1e-12)
    assert ph._multiple_correlation(e2, [e1, np.eye(6)[2]]) == pytest.approx(0.0, abs=1e-15)


def test_context_residual_and_chi(al_setup) -> None:
    _, sh, prop = al_setup
    rng = np.random.default_rng(5)
    parts = Parts(1.0 + 0.1 * rng.standard_normal(sh.n) + 0j, 1.0 + 0.05j * rng.standard_normal(sh.n),
                  1e-3 * sh.G0 * rng.standard_normal(sh.n))
    Rb = prop.rr.response({KD: 31.0})
    ctx = ph._Context(sh, parts, {KD: 31.0}, Rb)
    R = prop.rr.response({KD: 31.0, AL: 7.2e10})
    r = (sh.Gm - parts.out_mult * (sh.G0 + parts.add + R - Rb) * parts.in_mult) / sh.sigma
    np.testing.assert_allclose(ctx.residual(R), np.sqrt(2) * np.r_[r.real, r.imag], rtol=1e-12)
    assert ctx.chi_at(prop.rr, AL, 7.2e10) == pytest.approx(2 * np.sum(np.abs(r) ** 2), rel=1e-12)


def _fisher_sd(rig, sh, path, v):
    """std of log p from central differences of rebuilds: 1 / sqrt(J^T J)."""
    h = 1e-4
    up = rebuilt_flat(rig, {path: v * np.exp(h)}, sh)
    dn = rebuilt_flat(rig, {path: v * np.exp(-h)}, sh)
    d = (up - dn) / (2 * h) / sh.sigma
    return 1.0 / np.sqrt(2.0 * np.sum(np.abs(d) ** 2))


def test_one_modulus_off_is_found_with_its_interval(rig, al_case) -> None:
    fd, sh, prop, cands = al_case
    first = cands[0]
    assert first.target == {"parameter": AL} and first.kind == "parameter_error"
    v, sd = first.theta[0], first.data["std"]
    assert abs(v - 7.35e10) < 3.5 * sd and sd < 0.01 * v
    # the std from the Fisher information of the rebuilt responses
    assert sd == pytest.approx(v * _fisher_sd(rig, sh, AL, v), rel=0.03)
    # the chi-square minimum along the parameter (rebuilds by python-control)
    c0 = chi(sh, rebuilt_flat(rig, {AL: v}, sh))
    for f in (1 - 0.3 * sd / v, 1 + 0.3 * sd / v):
        assert chi(sh, rebuilt_flat(rig, {AL: v * f}, sh)) > c0
    # its response change against the rebuild, and at another value
    np.testing.assert_allclose(first.data["add"], rebuilt_flat(rig, {AL: v}, sh) - sh.G0, rtol=1e-6,
                               atol=1e-8 * np.abs(sh.G0).max())
    np.testing.assert_allclose(first.data["add_at"](7.1e10), rebuilt_flat(rig, {AL: 7.1e10}, sh) - sh.G0,
                               rtol=1e-6, atol=1e-8 * np.abs(sh.G0).max())
    assert first.data["initial_value"] == 7e10 and first.data["rig"] is prop.rr
    assert first.data["confounded"] == [] and first.data["fitted_with"] == [] and "screened_only" not in first.data
    # the screened-only ones after the two refined
    rest = cands[2:]
    assert all(c.data.get("screened_only") is True and c.data["std"] is None for c in rest if "members" not in c.data)
    assert "screened_only" not in cands[1].data and cands[1].data["std"] > 0
    assert {c.target["parameter"] for c in cands if "members" not in c.data} <= {STEEL, AL, KS, KP, KD}
    # (the checks of the proposal run share this test: mutmut attributes the module fixture's run to
    # the first test that uses it)
    # one error: no group
    assert not [c for c in cands if "members" in c.data]
    # k_s and K_P are confounded: the loop stiffness sees K_P - k_s, a unit of k_s is minus a unit of K_P
    by = {c.target["parameter"]: c for c in cands}
    assert len(by) == len(cands)
    lead = [p for p in (KS, KP) if p in by]
    assert len(lead) == 1  # only one of them is moved
    other = KP if lead[0] == KS else KS
    conf = by[lead[0]].data["confounded"]
    assert [c[0] for c in conf] == [other]
    _, corr, a, q0 = conf[0]
    assert abs(corr) > 0.999 and a == pytest.approx(-1.0, abs=2e-3) and q0 == prop.rr.initial[other]
    # every other parameter is proposed (the confounded one only through its leader)
    assert set(by) == {AL, KD, lead[0]}
    assert by[KD].data.get("screened_only") is True and by[KD].data["confounded"] == []
    assert "parameter_confounded" not in sh.extra  # nothing accepted: no span to lie in


def test_two_errors_give_a_group_candidate(rig, two_case) -> None:
    fd, sh, prop, cands = two_case
    groups = [c for c in cands if "members" in c.data]
    assert len(groups) == 1
    g = groups[0]
    names = g.target["parameter"].split(" + ")
    assert set(names) == {AL, KD}
    vals = dict(zip(names, g.theta, strict=True))
    for m in g.data["members"]:
        p = m.target["parameter"]
        assert m.theta[0] == vals[p] and m.data["fitted_with"] == [q for q in names if q != p]
        assert m.data["std"] > 0
        truth = {AL: 7.35e10, KD: 45.0}[p]
        assert abs(m.theta[0] - truth) < 4 * m.data["std"], (p, m.theta[0], m.data["std"])
    np.testing.assert_allclose(g.data["add"], rebuilt_flat(rig, vals, sh) - sh.G0, rtol=1e-6,
                               atol=1e-8 * np.abs(sh.G0).max())
    assert g.kind == "parameter_error" and g.theta == tuple(vals[p] for p in names)
    # the members' std: v sqrt(inv(J^T J)) of log p, J from central differences of rebuilds
    J = []
    for p in names:
        up = rebuilt_flat(rig, {**vals, p: vals[p] * np.exp(1e-4)}, sh)
        dn = rebuilt_flat(rig, {**vals, p: vals[p] * np.exp(-1e-4)}, sh)
        d = (up - dn) / 2e-4 / sh.sigma
        J.append(np.sqrt(2) * np.r_[d.real, d.imag])
    J = np.array(J).T
    sd_log = np.sqrt(np.diag(np.linalg.inv(J.T @ J)))
    for k, m in enumerate(g.data["members"]):
        assert m.target["parameter"] == names[k]
        assert m.data["std"] == pytest.approx(vals[names[k]] * sd_log[k], rel=0.05)
        assert m.data["confounded"] == [] and m.kind == "parameter_error"
    # the joint fit is better than either single one by more than the member threshold
    need = max(np.log(2 * sh.n), stats.chi2.isf(0.01 / 5, 1))
    c_g = chi(sh, rebuilt_flat(rig, vals, sh))
    singles = [c for c in cands if "members" not in c.data and not c.data.get("screened_only")]
    best_single = min(chi(sh, rebuilt_flat(rig, {c.target["parameter"]: c.theta[0]}, sh)) for c in singles)
    assert best_single - c_g > need


def test_accepted_errors_are_the_base_of_the_next_round(rig, two_case) -> None:
    fd, sh, prop, cands = two_case
    first = next(c for c in cands if c.target["parameter"] == KD)
    acc = ph.settle_parameter_errors([first])
    from app.engine.diagnose.base import parts_of

    parts = parts_of(acc, sh)
    nxt = prop(sh, parts, acc)
    assert all(c.target["parameter"] != KD for c in nxt)
    al = next(c for c in nxt if c.target["parameter"] == AL)
    base = {KD: first.theta[0]}
    assert abs(al.theta[0] - 7.35e10) < 4 * al.data["std"]
    np.testing.assert_allclose(al.data["add"], rebuilt_flat(rig, {**base, AL: al.theta[0]}, sh)
                               - rebuilt_flat(rig, base, sh), rtol=1e-5, atol=1e-8 * np.abs(sh.G0).max())


def test_targets_are_the_measured_mode_frequencies(rig, al_setup) -> None:
    _, sh, prop = al_setup
    targets, lam0 = prop._targets(sh, Parts.identity(sh.n), [], {})
    modes = build_rig(with_parameters(rig, {AL: 7.35e10})).modes
    model_modes = build_rig(rig).modes
    got = {t["mode"]: t["value"] for t in targets}
    assert set(got) == {1, 2}
    for k in (1, 2):
        # a mode-shift fit (residues kept) of the measured mode: within 0.5 % of the truth, far from the model
        w_true, w_model = modes[k - 1].omega_n_rad_s, model_modes[k - 1].omega_n_rad_s
        assert got[k] == pytest.approx(w_true, rel=5e-3)
        if k == 2:
            assert abs(got[k] - w_true) < 0.2 * abs(w_true - w_model)
        assert abs(lam0[k]) == pytest.approx(model_modes[k - 1].omega_n_rad_s, rel=1e-6)
    # with an accepted change the modes are those of the rig as it stands
    targets2, lam2 = prop._targets(sh, Parts.identity(sh.n), [], {KD: 45.0})
    kd_modes = build_rig(with_parameters(rig, {KD: 45.0})).modes
    for k in lam2:
        assert abs(lam2[k]) == pytest.approx(kd_modes[k - 1].omega_n_rad_s, rel=1e-6)


def test_screen_step_from_the_rebuilt_poles(rig, al_setup) -> None:
    _, sh, prop = al_setup
    parts = Parts.identity(sh.n)
    targets, lam0 = prop._targets(sh, parts, [], {})
    ctx = ph._Context(sh, parts, {}, sh.G0)
    sens, poles = prop._sensitivities(sh, parts, {}, sh.G0, [AL, KD])
    assert set(sens) == {AL, KD} and set(poles) == {AL, KD}
    got = prop._screen(ctx, targets, lam0, poles, [AL, KD])
    assert [g[0] for g in got] == sorted(g[0] for g in got)
    by = {p: (c, v) for c, p, v in got}
    # the least-squares step in log p from the poles of the rig rebuilt at exp(1e-4) times the value
    moved = np.linalg.eigvals(build_rig(with_parameters(rig, {AL: 7e10 * np.exp(1e-4)})).model.A)
    S, t = [], []
    for tg in targets:
        lam = lam0[tg["mode"]]
        S.append((np.log(abs(moved[np.argmin(np.abs(moved - lam))])) - np.log(abs(lam))) / 1e-4)
        t.append(np.log(tg["value"] / abs(lam)))
    S, t = np.array(S), np.array(t)
    delta = float(np.clip(S @ t / (S @ S), -np.log(2), np.log(2)))
    assert by[AL][1] == pytest.approx(7e10 * np.exp(delta), rel=1e-4)
    assert by[AL][0] == pytest.approx(chi(sh, rebuilt_flat(rig, {AL: by[AL][1]}, sh)), rel=1e-5)
    # the sensitivity: the weighted response change per unit log p
    want = (rebuilt_flat(rig, {AL: 7e10 * np.exp(1e-4)}, sh) - sh.G0) / 1e-4 / sh.sigma
    np.testing.assert_allclose(sens[AL], np.sqrt(2) * np.r_[want.real, want.imag], rtol=1e-3,
                               atol=1e-6 * np.abs(want).max())
    # no targets: no step
    got0 = prop._screen(ctx, [], {}, poles, [AL])
    assert got0[0][2] == 7e10


def test_screen_clips_the_step_to_a_factor_two(al_setup) -> None:
    _, sh, prop = al_setup
    ctx = ph._Context(sh, Parts.identity(sh.n), {}, sh.G0)
    lam = complex(-5.0, 100.0)
    # a parameter that moves the pole by 1e-4 relative per 1e-4 log p (S = 1) and targets x e^3, x e^-3
    poles = {AL: np.array([lam * np.exp(1e-4)])}
    for f, want in ((np.exp(3.0), 2.0), (np.exp(-3.0), 0.5), (np.exp(0.1), np.exp(0.1))):
        got = prop._screen(ctx, [{"mode": 1, "value": abs(lam) * f}], {1: lam}, poles, [AL])
        assert got[0][2] == pytest.approx(7e10 * want, rel=1e-6)
    # a parameter that does not move the pole: no step
    got = prop._screen(ctx, [{"mode": 1, "value": abs(lam) * 1.5}], {1: lam}, {AL: np.array([lam])}, [AL])
    assert got[0][2] == 7e10
    assert prop._screen(ctx, [], {}, {}, [AL]) == []  # no poles for it (a failed rebuild)
    # a parameter without poles is skipped, the next one still screened
    got = prop._screen(ctx, [{"mode": 1, "value": abs(lam) * 1.5}], {1: lam}, {KD: np.array([lam])}, [AL, KD])
    assert [g[1] for g in got] == [KD]


def test_confounded_leader_directly(al_setup) -> None:
    prop = al_setup[2]
    t = np.array([1.0, 2.0, -1.0, 0.5])
    sens = {KS: 2.0 * t + 1e-4, KP: t, AL: np.array([0.0, 0.0, 0.0, 0.0]), KD: np.array([2.0, -1.0, 0.0, 0.0])}
    got = prop._confounded_leader(sens, KS, [AL, KD, KP], 0.99)
    assert got[0] == KP
    cos = float(sens[KS] @ t) / np.sqrt((sens[KS] @ sens[KS]) * (t @ t))
    assert got[1] == pytest.approx(-cos, rel=1e-12)
    alpha = float(sens[KS] @ t) / float(t @ t)
    assert got[2] == pytest.approx(alpha * 6e4 / 2e4, rel=1e-12) and got[3] == 2e4
    assert prop._confounded_leader(sens, KS, [KD], 0.99) is None
    assert prop._confounded_leader({KS: -t, KP: t}, KS, [KP], 0.99)[1] == pytest.approx(1.0)  # anti-parallel
    # below the threshold
    s = t + np.array([0.0, 0.0, 0.0, 1.0])
    c = float(s @ t) / np.sqrt((s @ s) * (t @ t))
    assert prop._confounded_leader({KS: s, KP: t}, KS, [KP], c - 1e-9) is not None
    assert prop._confounded_leader({KS: s, KP: t}, KS, [KP], c + 1e-9) is None


def test_calibrated_start_and_refine(rig, al_setup) -> None:
    _, sh, prop = al_setup
    parts = Parts.identity(sh.n)
    targets, _ = prop._targets(sh, parts, [], {})
    assert prop._calibrated_start({}, AL, 1.23e10, []) == 1.23e10
    v = prop._calibrated_start({}, AL, 7e10, targets)
    # calibrated to the two measured frequencies: the modulus that puts mode 2 there (mode 2 is the sensitive one)
    assert v == pytest.approx(7.35e10, rel=0.01)
    ctx = ph._Context(sh, parts, {}, sh.G0)
    for start in (2e11, 1e10):  # beyond the bounds: clipped to a factor two first
        got = prop._refine(ctx, AL, start)
        assert got is not None
        assert got[0] == pytest.approx(7.35e10, rel=0.005) or abs(got[0] - 7.35e10) < 4 * got[1]
        assert got[1] == pytest.approx(got[0] * _fisher_sd(rig, sh, AL, got[0]), rel=0.05)


def test_joint_reaches_the_chi_square_minimum(rig, two_setup) -> None:
    _, sh, prop = two_setup
    ctx = ph._Context(sh, Parts.identity(sh.n), {}, sh.G0)
    vals, c, cov = prop._joint(ctx, {AL: 7.2e10, KD: 40.0})
    assert c == pytest.approx(chi(sh, rebuilt_flat(rig, vals, sh)), rel=1e-6)
    sd = np.sqrt(np.diag(cov))
    for k, p in enumerate((AL, KD)):
        for f in (-0.3, 0.3):
            moved = {**vals, p: vals[p] * np.exp(f * sd[k])}
            assert chi(sh, rebuilt_flat(rig, moved, sh)) > c
    # the covariance of log p: inverse Fisher information from central differences
    J = []
    for p in (AL, KD):
        up = rebuilt_flat(rig, {**vals, p: vals[p] * np.exp(1e-4)}, sh)
        dn = rebuilt_flat(rig, {**vals, p: vals[p] * np.exp(-1e-4)}, sh)
        d = (up - dn) / 2e-4 / sh.sigma
        J.append(np.sqrt(2) * np.r_[d.real, d.imag])
    J = np.array(J).T
    np.testing.assert_allclose(cov, np.linalg.inv(J.T @ J), rtol=0.05)
    # the steps stay within a factor two of the model's values
    vals2, _, _ = prop._joint(ctx, {KD: 59.0})
    assert 15.0 <= vals2[KD] <= 60.0


# --------------------------------------------------------------------------------------------
# notes


def test_confounded_notes(al_setup) -> None:
    _, sh, prop = al_setup
    e = pe(12.0, v0=10.0, confounded=[("q.a", -0.9999, -1.0, 3.0)])
    e2 = Effect("parameter_error", {"parameter": "p.y"}, (5.0,), {"initial_value": 5.0, "rig": prop.rr})
    notes = ph.confounded_notes([Effect("input_gain", {"input": "u"}, (1.0,)), e2, e], sh)
    assert notes == [("p.x and q.a are confounded by the data (correlation -0.9999): only p.x -1 * q.a is "
                      "determined, 9 (was 7); the value of p.x holds with q.a at the model's value; fix all but one "
                      "of them (or measure one) to separate them")]
    e3 = pe(12.0, v0=10.0, confounded=[("q.a", -0.9999, -1.0, 3.0), ("q.b", 0.99871, 1.0, 1.0)])
    assert ph.confounded_notes([e3], sh)[0].startswith(
        "p.x and q.a, q.b are confounded by the data (correlation -0.9999, +0.9987): only p.x -1 * q.a +1 * q.b is "
        "determined, 10 (was 8); the value of p.x holds with q.a, q.b at")
    from dataclasses import replace

    sh2 = replace(sh, extra={"parameter_confounded": {"p.z": (("p.y",), "p.z not moved"),
                                                      "p.w": (("p.y", "p.v"), "p.w not moved"),
                                                      "p.y": ((), "p.y itself")}})
    assert ph.confounded_notes([e2], sh2) == ["p.z not moved"]
    # nothing moved: a note whose "moved" set is empty stands (the empty set is in every set)
    assert ph.confounded_notes([], sh2) == ["p.y itself"]


def test_a_parameter_in_the_span_of_an_accepted_one_is_not_moved(al_setup) -> None:
    """With k_s accepted, K_P's sensitivity lies in its span (they enter as K_P - k_s): not proposed,
    noted; the others are."""
    _, sh0, prop = al_setup
    from dataclasses import replace

    from app.engine.diagnose.base import parts_of

    sh = replace(sh0, extra={})
    acc = ph.settle_parameter_errors(_accepted(prop, {KS: 2.05e4}))
    nxt = prop(sh, parts_of(acc, sh), acc)
    got = {c.target["parameter"] for c in nxt if "members" not in c.data}
    assert KP not in got and KS not in got and {AL, KD} <= got
    by, text = sh.extra["parameter_confounded"][KP]
    assert by == (KS,) and text == (f"{KP} was not moved: its effect on the response lies in the span of the "
                                     f"parameters already moved ({KS}), so the data cannot tell it apart from them")
    assert set(sh.extra["parameter_confounded"]) == {KP}


def test_joint_stops_at_the_bounds(rig, al_setup) -> None:
    """With the model's value set so that the truth (7.35e10) lies beyond a factor two, the fit ends on
    the bound: 2 x 3e10 from below, 1.6e11 / 2 from above."""
    fd, sh, prop = al_setup
    ctx = ph._Context(sh, Parts.identity(sh.n), {}, sh.G0)
    for v0, start, bound in ((3e10, 5e10, 6e10), (1.6e11, 1e11, 8e10)):
        rr = ph.RigResponses(rig, [fd], list(sh.channels), sh.factor, sh.G0, {AL: v0})
        p = ph._ParameterProposer(rr, prop.model, [AL])
        vals, _, _ = p._joint(ctx, {AL: start})
        assert vals[AL] == pytest.approx(bound, rel=1e-12)


def test_targets_of_an_accepted_rig_do_not_reuse_the_models_modal_data(rig, al_setup) -> None:
    from dataclasses import replace

    from app.engine.diagnose import modes as dmodes

    _, sh0, prop = al_setup
    sh = replace(sh0, extra={})
    dmodes.modal_data(prop.model, sh)  # cached, as the diagnosis does for the model
    _, lam = prop._targets(sh, Parts.identity(sh.n), [], {KD: 45.0})
    kd_modes = build_rig(with_parameters(rig, {KD: 45.0})).modes
    for k in lam:
        assert abs(lam[k]) == pytest.approx(kd_modes[k - 1].omega_n_rad_s, rel=1e-6)
        assert -lam[k].real / abs(lam[k]) == pytest.approx(kd_modes[k - 1].zeta, rel=1e-4)


def test_two_leaders_make_a_group(rig, model, two_setup) -> None:
    """With only the two parameters that are off tried, both are refined and the group is proposed."""
    fd, sh0, _ = two_setup
    from dataclasses import replace

    sh = replace(sh0, extra={})
    prop = ph.proposer(rig, model, [fd], sh, parameters=[AL, KD])
    cands = prop(sh, Parts.identity(sh.n), [])
    groups = [c for c in cands if "members" in c.data]
    assert len(groups) == 1 and set(groups[0].target["parameter"].split(" + ")) == {AL, KD}
    assert len(cands) == 3 and all(not c.data.get("screened_only") for c in cands)
