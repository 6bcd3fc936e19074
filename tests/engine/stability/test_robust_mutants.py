"""Robust b_max, checked against independent references (the mutation tests of robust.py).

Distributions against scipy.stats; the uniforms against their documented construction
(SeedSequence(seed, spawn_key=(0, i)), Latin hypercube strata from spawn_key=(1, j)); the
fast rig path against :func:`app.engine.stability.bmax.b_max` of :func:`build_rig`'s
model on rigs that exercise every branch (no, one and two PD loops, filtered and
unfiltered derivatives, a spring support with Rayleigh damping, velocity sensors); the
summary against numpy/scipy statistics of the sample values and a hand-binned variance
ratio; the sweep's indexing against numpy.unravel_index.
"""

from __future__ import annotations

import copy
import functools
import json
import math
import pickle
import warnings

import numpy as np
import pytest
import scipy.stats

from app.engine.core.errors import InvalidParameterError
from app.engine.stability.bmax import b_max
from app.engine.stability.robust import (
    Distribution,
    RigSampler,
    RobustProblem,
    SampleResult,
    SweepProblem,
    _structure,
    first_order_share,
    nominal_b_max,
    sample_uniforms,
    samples_table,
    summarise,
)
from app.engine.structure.rig import RigDescription, build_rig, get_parameter, with_parameters
from tests.helpers import small_rig_doc

EDGE = 2.0**-53  # u = 0 and u = 1 map to the nearest probabilities inside (0, 1): 2^-53 and 1 - 2^-53


def small(**over) -> RigDescription:
    return RigDescription.from_dict(small_rig_doc(**over))


def doc_with(change) -> dict:
    doc = copy.deepcopy(small_rig_doc())
    change(doc)
    return doc


def reference(desc: RigDescription, values: dict | None = None, output: str = "y_t", input: str = "w"):
    """b_max of build_rig's model (the engine's generic routine), the independent reference."""
    if values:
        desc = with_parameters(desc, values)
    return _reference(json.dumps(desc.to_dict(), sort_keys=True), output, input)


@functools.cache
def _reference(doc: str, output: str, input: str):
    """(Cached: it runs nothing of robust.py, so a mutant cannot change it.)"""
    return b_max(build_rig(RigDescription.from_dict(json.loads(doc))).model, output, input)


def ref_uniforms(n_params: int, start: int, stop: int, seed: int, total: int | None = None) -> np.ndarray:
    """The documented construction of sample_uniforms, written out."""
    rows = []
    for i in range(start, stop):
        rows.append(np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(0, i))).random(n_params))
    u = np.array(rows).reshape(stop - start, n_params)
    if total is not None:
        for j in range(n_params):
            perm = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(1, j))).permutation(total)
            u[:, j] = (u[:, j] + perm[start:stop]) / total
    return u


def refused(fn, field: str, *words: str, exact: str | None = None) -> InvalidParameterError:
    with pytest.raises(InvalidParameterError) as e:
        fn()
    assert e.value.field == field, (e.value.field, field)
    if exact is not None:
        assert str(e.value) == exact, str(e.value)
    for w in words:
        assert w in str(e.value), (w, str(e.value))
    return e.value


# --------------------------------------------------------------------------- distributions


U = np.array([0.0, 1e-30, EDGE, 1e-6, 0.01, 0.3, 0.5, 0.77, 0.99, 1.0 - 1e-9, np.nextafter(1.0, 0.0), 1.0])
Q = np.clip(U, EDGE, 1.0 - EDGE)


def lognormal_ref(mean: float, std: float):
    s = math.sqrt(math.log(1.0 + (std / mean) ** 2))
    return scipy.stats.lognorm(s=s, scale=mean * math.exp(-s * s / 2.0))


@pytest.mark.parametrize(("doc", "ref"), [
    ({"dist": "normal", "mean": -3.0, "std": 0.25}, scipy.stats.norm(-3.0, 0.25)),
    ({"dist": "uniform", "low": -1.0, "high": 3.0}, scipy.stats.uniform(-1.0, 4.0)),
    ({"dist": "lognormal", "mean": 5.0, "std": 4.0}, lognormal_ref(5.0, 4.0)),
    ({"dist": "lognormal", "mean": 0.3, "std": 0.01}, lognormal_ref(0.3, 0.01)),
    ({"dist": "truncated_normal", "mean": 1.0, "std": 2.0, "low": 0.5, "high": 3.0},
     scipy.stats.truncnorm(-0.25, 1.0, loc=1.0, scale=2.0)),
    ({"dist": "truncated_normal", "mean": 2.0, "std": 0.5, "low": 2.0, "high": 4.0},
     scipy.stats.truncnorm(0.0, 4.0, loc=2.0, scale=0.5)),
])
def test_ppf_equals_scipy_with_the_ends_clipped(doc, ref):
    d = Distribution.from_dict(doc, "p")
    got = d.ppf(U)
    assert got.shape == U.shape and got.dtype == np.float64
    assert np.all(np.isfinite(got))
    np.testing.assert_allclose(got, ref.ppf(Q), rtol=1e-12, atol=0)
    # 0 and 1 are the nearest probabilities inside (0, 1); the list and 2-D input work alike
    assert d.ppf([0.0])[0] == got[2] and d.ppf(1.0) == got[-2]
    np.testing.assert_array_equal(d.ppf(U.reshape(3, 4)), got.reshape(3, 4))
    # single-precision probabilities are taken as the doubles they are (the quantiles in double)
    u32 = U.astype(np.float32)
    got32 = d.ppf(u32)
    assert got32.dtype == np.float64 and np.all(np.isfinite(got32))
    np.testing.assert_allclose(got32, ref.ppf(np.clip(u32.astype(float), EDGE, 1.0 - EDGE)), rtol=1e-12, atol=0)
    if doc["dist"] == "lognormal":  # the parameters are the mean and std of the quantity itself
        assert ref.mean() == pytest.approx(doc["mean"], rel=1e-12)
        assert ref.std() == pytest.approx(doc["std"], rel=1e-12)
    if doc["dist"] != "uniform":
        assert d.to_dict() == doc


@pytest.mark.parametrize("doc", [
    {"dist": "normal", "mean": 7.5, "std": 0.0},
    {"dist": "lognormal", "mean": 7.5, "std": 0.0},
    {"dist": "truncated_normal", "mean": 7.5, "std": 0.0, "low": 7.0, "high": 8.0},
    {"dist": "truncated_normal", "mean": 7.5, "std": 1.0, "low": 7.5, "high": 7.5},
    {"dist": "uniform", "low": 7.5, "high": 7.5},
])
def test_degenerate_distributions_are_the_point(doc):
    d = Distribution.from_dict(doc, "p")
    got = d.ppf(np.full((2, 3), 0.3))
    assert got.shape == (2, 3)
    np.testing.assert_array_equal(got, np.full((2, 3), 7.5))
    np.testing.assert_array_equal(d.ppf(U), np.full(U.shape, 7.5))


def test_from_dict_values_and_round_trip():
    d = Distribution.from_dict({"dist": "truncated_normal", "mean": 2, "std": 1, "low": -1, "high": 5}, "x")
    assert (d.dist, d.mean, d.std, d.low, d.high) == ("truncated_normal", 2.0, 1.0, -1.0, 5.0)
    assert all(isinstance(v, float) for v in (d.mean, d.std, d.low, d.high))
    u = Distribution.from_dict({"dist": "uniform", "low": 1, "high": 2, "mean": None}, "x")
    assert (u.dist, u.mean, u.std, u.low, u.high) == ("uniform", None, None, 1.0, 2.0)
    assert u.to_dict() == {"dist": "uniform", "low": 1.0, "high": 2.0}
    assert Distribution.from_dict(u.to_dict(), "x") == u
    n = Distribution.from_dict({"dist": "normal", "mean": -1.0, "std": 0.0, "low": None, "high": None}, "x")
    assert n == Distribution("normal", -1.0, 0.0)
    assert n.to_dict() == {"dist": "normal", "mean": -1.0, "std": 0.0}
    ln = Distribution.from_dict({"dist": "lognormal", "mean": 1e-9, "std": 5.0}, "x")
    assert ln.to_dict() == {"dist": "lognormal", "mean": 1e-9, "std": 5.0}


def test_from_dict_refusals_name_the_field():
    f = Distribution.from_dict
    refused(lambda: f([1, 2], "E"), "E", "E must be an object")
    refused(lambda: f(None, "E"), "E", "must be an object")
    refused(lambda: f({"dist": "beta"}, "E"), "E.dist", "E.dist must be one of", "'normal'", "'truncated_normal'",
            "'beta'")
    refused(lambda: f({"mean": 1.0, "std": 1.0}, "E"), "E.dist", "got None")
    refused(lambda: f({"dist": None, "mean": 1.0, "std": 1.0}, "E"), "E.dist")
    refused(lambda: f({"dist": "normal", "mean": 1.0, "std": 1.0, "low": 0.0}, "E"), "E.low",
            "E.low is not a parameter of a normal distribution", "(it takes ['mean', 'std'])")
    refused(lambda: f({"dist": "uniform", "low": 0.0, "high": 1.0, "std": 1.0}, "E"), "E.std",
            "of a uniform distribution", "['low', 'high']")
    refused(lambda: f({"dist": "lognormal", "mean": 1.0, "std": 1.0, "zeta": 1.0}, "E"), "E.zeta")
    for v in ("1", True, False, math.inf, -math.inf, math.nan, [1.0]):
        refused(lambda v=v: f({"dist": "normal", "mean": v, "std": 1.0}, "E"), "E.mean",
                "E.mean must be a finite number")
        refused(lambda v=v: f({"dist": "truncated_normal", "mean": 1.0, "std": 1.0, "low": 0.0, "high": v}, "E"),
                "E.high", "E.high must be a finite number")
    refused(lambda: f({"dist": "normal", "mean": 1.0}, "E"), "E.std", "E.std must be a finite number")
    refused(lambda: f({"dist": "normal", "mean": 1.0, "std": -1e-300}, "E"), "E.std", "E.std must be >= 0")
    refused(lambda: f({"dist": "lognormal", "mean": 0.0, "std": 1.0}, "E"), "E.mean",
            "E.mean of a lognormal must be > 0")
    refused(lambda: f({"dist": "lognormal", "mean": -2.0, "std": 1.0}, "E"), "E.mean")
    refused(lambda: f({"dist": "uniform", "low": 2.0, "high": 1.999}, "E"), "E.high", "E.low must be <= high")
    refused(lambda: f({"dist": "truncated_normal", "mean": 0.0, "std": 1.0, "low": 1.0, "high": -1.0}, "E"),
            "E.high")
    refused(lambda: f({"dist": "truncated_normal", "mean": 3.5, "std": 1.0, "low": 1.0, "high": 3.0}, "E"),
            "E.mean", "E.mean must lie in [low, high]")
    refused(lambda: f({"dist": "truncated_normal", "mean": 0.5, "std": 1.0, "low": 1.0, "high": 3.0}, "E"),
            "E.mean")
    # the accepted edges
    assert f({"dist": "normal", "mean": -1.0, "std": 0}, "E").std == 0.0
    assert f({"dist": "truncated_normal", "mean": 3.0, "std": 1.0, "low": 1.0, "high": 3.0}, "E").mean == 3.0
    assert f({"dist": "truncated_normal", "mean": 1.0, "std": 1.0, "low": 1.0, "high": 3.0}, "E").mean == 1.0
    assert f({"dist": "uniform", "low": 2, "high": 2}, "E").high == 2.0


# --------------------------------------------------------------------------- uniforms


def test_uniforms_follow_the_documented_construction():
    got = sample_uniforms(3, 5, 12, seed=0)
    assert got.shape == (7, 3)
    np.testing.assert_array_equal(got, ref_uniforms(3, 5, 12, 0))
    np.testing.assert_array_equal(sample_uniforms(2, 0, 4, 42, "random", total=1), ref_uniforms(2, 0, 4, 42))
    assert sample_uniforms(4, 3, 3, seed=1).shape == (0, 4)
    assert np.all((got >= 0) & (got < 1))


def test_latin_hypercube_follows_the_documented_construction():
    total = 25
    whole = sample_uniforms(3, 0, total, seed=9, sampling="latin_hypercube", total=total)
    np.testing.assert_array_equal(whole, ref_uniforms(3, 0, total, 9, total))
    for j in range(3):  # exactly one sample per stratum per parameter
        np.testing.assert_array_equal(np.sort(np.floor(whole[:, j] * total)), np.arange(total))
    assert np.all((whole >= 0) & (whole < 1))
    part = sample_uniforms(3, 7, 19, 9, "latin_hypercube", total)
    np.testing.assert_array_equal(part, whole[7:19])
    np.testing.assert_array_equal(sample_uniforms(3, 7, 19, 9, "latin_hypercube", 40), ref_uniforms(3, 7, 19, 9, 40))
    # total == stop is enough
    np.testing.assert_array_equal(sample_uniforms(2, 3, 6, 9, "latin_hypercube", 6), ref_uniforms(2, 3, 6, 9, 6))


def test_uniform_refusals():
    refused(lambda: sample_uniforms(2, 0, 3, 1, "sobol"), "sampling", "sampling must be one of",
            "'random'", "'latin_hypercube'")
    refused(lambda: sample_uniforms(2, 0, 3, -1), "seed", exact="seed must be >= 0")
    lhs = "Latin hypercube sampling needs the total sample count"
    refused(lambda: sample_uniforms(2, 0, 3, 1, "latin_hypercube"), "samples", exact=lhs)
    refused(lambda: sample_uniforms(2, 0, 3, 1, "latin_hypercube", total=2), "samples", exact=lhs)


# --------------------------------------------------------------------------- the rig sampler


def test_sampler_refusals_name_the_field():
    desc = small()
    refused(lambda: RigSampler(desc, ("actuators[0].controller",)), "actuators[0].controller",
            "parameter 'actuators[0].controller' is not a number in the rig", "'pd'")
    refused(lambda: RigSampler(desc, ("actuators[0].kd_Ns_per_m", "segments[0].part")), "segments[0].part",
            "not a number")
    refused(lambda: RigSampler(desc, ("actuators[0].position",)), "actuators[0].position", "not a number")
    refused(lambda: RigSampler(desc, ("actuators[7].kd_Ns_per_m",)), "actuators[7].kd_Ns_per_m")
    refused(lambda: RigSampler(desc, ("materials.al.E_Pa",), output="y_x"), "output",
            "output 'y_x' is not a sensor of the rig")
    refused(lambda: RigSampler(desc, ("materials.al.E_Pa",), input="y_t"), "input",
            "input 'y_t' is not an actuator input of the rig")
    ok = RigSampler(desc, ("actuators[1].position.node", "segments[0].elements"), output="dy_a", input="u")
    np.testing.assert_array_equal(ok.nominal_values(), [11.0, 3.0])


def test_with_values_writes_the_paths():
    desc = small()
    paths = ("materials.al.E_Pa", "segments[1].section.b_m", "actuators[0].kd_Ns_per_m",
             "damping.modes[0].zeta", "sensors[0].position.distance_m")
    sampler = RigSampler(desc, paths)
    nominal = [get_parameter(desc, p) for p in paths]
    np.testing.assert_array_equal(sampler.nominal_values(), nominal)
    for vals in ([6.5e10, 0.035, 55.0, 0.03, 0.12], [7.5e10, 0.045, 20.0, 0.01, 0.2], nominal):
        got = sampler.with_values(np.array(vals))
        for p, v in zip(paths, vals, strict=True):
            assert get_parameter(got, p) == v and isinstance(get_parameter(got, p), float)
        assert got == with_parameters(desc, dict(zip(paths, vals, strict=True)))
    assert sampler.desc == desc  # the nominal rig is untouched
    with pytest.raises(ValueError):
        sampler.with_values([1.0, 2.0])


def test_evaluate_statuses():
    desc = small()
    bad = RigSampler(desc, ("materials.al.E_Pa",)).evaluate([-1.0])
    assert (bad.b_max, bad.chatter_frequency_rad_s, bad.status) == (0.0, 0.0, "invalid")
    assert "materials.al.E_Pa" in bad.reason or "al" in bad.reason
    # a damping mode beyond the model: the structure refuses, the sample fails (so does build_rig)
    far = RigDescription.from_dict(doc_with(lambda d: d["damping"]["modes"].append({"mode": 21, "zeta": 0.05})))
    with pytest.raises(InvalidParameterError) as e:
        build_rig(far)
    assert e.value.field == "damping.modes"
    refused(lambda: _structure(far), "damping.modes", exact="damping mode 21 does not exist")  # as build_rig
    r = RigSampler(far, ("actuators[0].kd_Ns_per_m",)).evaluate([30.0])
    assert (r.b_max, r.chatter_frequency_rad_s, r.status) == (0.0, 0.0, "failed")
    assert r.reason == "damping mode 21 does not exist"
    # the last mode (20 of 20 modes) can be given its own ratio
    last = RigDescription.from_dict(doc_with(lambda d: d["damping"]["modes"].append({"mode": 20, "zeta": 0.05})))
    got = RigSampler(last, ("actuators[0].kd_Ns_per_m",)).evaluate([30.0])
    assert got.status == "ok" and got.b_max == pytest.approx(reference(last).b_max, rel=1e-9)


def test_unstable_reason_counts_the_poles():
    desc = small()
    for kp in (0.0, 5.0e3, 8140.0):
        r = RigSampler(desc, ("actuators[0].kp_N_per_m",)).evaluate([kp])
        poles = np.linalg.eigvals(build_rig(with_parameters(desc, {"actuators[0].kp_N_per_m": kp})).model.A)
        n = int(np.sum(poles.real >= 0))
        assert n >= 1
        if kp == 8140.0:  # just unstable: the growth rate is below 1/s
            assert 0.1 < poles.real.max() < 1.0
        assert (r.b_max, r.chatter_frequency_rad_s, r.status) == (0.0, 0.0, "unstable")
        assert r.reason == f"{n} closed-loop pole(s) with Re >= 0"
    # just stable (k_p slightly above k_s): a b_max, not unstable
    r = RigSampler(desc, ("actuators[0].kp_N_per_m",)).evaluate([2.5e4])
    assert r.status == "ok"
    assert r.b_max == pytest.approx(reference(desc, {"actuators[0].kp_N_per_m": 2.5e4}).b_max, rel=1e-9)


def test_the_structure_is_reused_only_for_controller_and_sensor_parameters():
    desc = small()
    paths = ("materials.steel.E_Pa", "actuators[0].kd_Ns_per_m", "sensors[0].position.distance_m",
             "mode_criterion.min_energy_share")
    sampler = RigSampler(desc, paths)
    nominal = list(sampler.nominal_values())
    seq = [nominal, [nominal[0], 45.0, 0.13, 0.5], [nominal[0], 45.0, 0.1, 0.6], [2.3e11, 45.0, 0.13, 0.5],
           [2.3e11, 20.0, 0.13, 0.5], nominal]
    seen = []
    for vals in seq:
        got = sampler.evaluate(vals)
        ref = reference(desc, dict(zip(paths, vals, strict=True)))
        assert got.status == "ok"
        assert got.b_max == pytest.approx(ref.b_max, rel=1e-9)
        assert got.chatter_frequency_rad_s == pytest.approx(ref.chatter_frequency_rad_s, rel=1e-6)
        assert len(sampler._cache) == 1  # one structure kept
        seen.append(next(iter(sampler._cache.values())))
    # the same structure for the first three (E unchanged), a new one when E changes
    assert seen[0] is seen[1] is seen[2]
    assert seen[3] is not seen[2] and seen[4] is seen[3] and seen[5] is not seen[4]
    # a pickled sampler (a Dask worker's copy) starts with no structure and gives the same b_max
    copy_ = pickle.loads(pickle.dumps(sampler))
    assert copy_._cache == {} and len(sampler._cache) == 1
    assert copy_.paths == sampler.paths and copy_.desc == desc
    assert copy_.evaluate(nominal) == sampler.evaluate(nominal)


def pd2(d):
    d["actuators"][1].update(controller="pd", ks_N_per_m=1e4, kp_N_per_m=3e4, kd_Ns_per_m=10.0)


def pd2_unfiltered(d):
    pd2(d)
    d["actuators"][1]["tau_D_s"] = 0.0


def unfiltered(d):
    d["actuators"][0]["tau_D_s"] = 0.0


def cancelled(d):
    d["actuators"][0] = {"name": "a1", "input": "u", "position": {"distance_m": 0.13}, "controller": "cancelled",
                         "tau_D_s": 1e-4}
    d["actuators"][1]["tau_D_s"] = 0.0


def springs(d):
    d["support"] = {"type": "springs", "k_translational_N_per_m": 1e7, "k_rotational_Nm_per_rad": 1e4}
    d["damping"] = {"type": "rayleigh", "alpha_per_s": 5.0, "beta_s": 1e-5}


def swapped_order(d):
    d["actuators"] = d["actuators"][::-1]
    d["sensors"] = d["sensors"][::-1]


@pytest.mark.parametrize("change", [unfiltered, pd2, pd2_unfiltered, cancelled, springs, swapped_order])
@pytest.mark.parametrize(("output", "input"), [("y_t", "w"), ("y_a", "u"), ("y_t", "u"), ("dy_t", "u")])
def test_channel_b_max_equals_the_generic_b_max(change, output, input):
    desc = RigDescription.from_dict(doc_with(change))
    sampler = RigSampler(desc, ("actuators[1].tau_D_s",), output=output, input=input)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no solver warnings (unknown options, ...) on the way
        got = sampler.evaluate(sampler.nominal_values())
    ref = reference(desc, output=output, input=input)
    assert got.status == "ok" and got.reason == ""
    assert got.b_max == pytest.approx(ref.b_max, rel=1e-9)
    assert got.chatter_frequency_rad_s == pytest.approx(ref.chatter_frequency_rad_s, rel=1e-6)
    assert nominal_b_max(sampler) == got


@pytest.mark.parametrize("kd", [0.5, 30.0])
def test_channel_b_max_of_a_lightly_damped_rig(kd):
    """zeta = 1e-4 on every structural mode: the minimum of Re G is a spike a few 1e-4 wide,
    found only on the grid points placed at the closed-loop poles."""
    desc = small(damping={"type": "modal", "modes": [], "other_zeta": 1e-4})
    got = RigSampler(desc, ("actuators[0].kd_Ns_per_m",)).evaluate([kd])
    ref = reference(desc, {"actuators[0].kd_Ns_per_m": kd})
    assert got.status == "ok"
    assert got.b_max == pytest.approx(ref.b_max, rel=1e-9)
    assert got.chatter_frequency_rad_s == pytest.approx(ref.chatter_frequency_rad_s, rel=1e-6)


def test_channel_b_max_picks_the_deepest_of_several_minima():
    """Base modes damped 5 %, the others 1 %: the velocity channel dy_t/u has two negative
    lobes of Re G, and the deeper is not the first one refined."""
    desc = small(damping={"type": "modal", "modes": [{"mode": 1, "zeta": 0.05}, {"mode": 2, "zeta": 0.05}],
                          "other_zeta": 0.01})
    for kd in (5.0, 30.0):
        got = RigSampler(desc, ("actuators[0].kd_Ns_per_m",), "dy_t", "u").evaluate([kd])
        ref = reference(desc, {"actuators[0].kd_Ns_per_m": kd}, "dy_t", "u")
        assert len(ref.local_minima_rad_s) >= 2
        assert got.b_max == pytest.approx(ref.b_max, rel=1e-9)
        assert got.chatter_frequency_rad_s == pytest.approx(ref.chatter_frequency_rad_s, rel=1e-6)


def test_channel_b_max_against_a_dense_frequency_scan():
    """b_max = -1 / (2 min Re G): a dense scan of build_rig's G near the reported frequency."""
    desc = RigDescription.from_dict(doc_with(pd2))
    got = RigSampler(desc, ("actuators[0].kd_Ns_per_m",)).evaluate([30.0])
    sub = build_rig(desc).model.select(["y_t"], ["w"])
    w = got.chatter_frequency_rad_s * np.linspace(0.999, 1.001, 2001)
    g = np.array([(sub.C @ np.linalg.solve(1j * x * np.eye(sub.A.shape[0]) - sub.A, sub.B) + sub.D)[0, 0]
                  for x in w])
    k = int(np.argmin(g.real))
    assert 0 < k < w.size - 1  # an interior minimum at the reported frequency
    assert got.chatter_frequency_rad_s == pytest.approx(w[k], rel=2e-6)
    assert got.b_max == pytest.approx(-1.0 / (2.0 * g.real[k]), rel=1e-9)


def test_no_chatter_limit_is_a_failed_sample():
    for out, inp in (("dy_t", "w"), ("dy_a", "u")):
        r = RigSampler(small(), ("actuators[0].kd_Ns_per_m",), output=out, input=inp).evaluate([30.0])
        assert (r.b_max, r.chatter_frequency_rad_s, r.status) == (0.0, 0.0, "failed")
        assert r.reason == f"Re G of {out}/{inp} is never negative: no chatter limit"


# --------------------------------------------------------------------------- the study


def problem(n: int = 12, sampling: str = "random", depth_limit: float | None = None) -> RobustProblem:
    sampler = RigSampler(small(), ("materials.steel.E_Pa", "actuators[0].kd_Ns_per_m", "actuators[0].kp_N_per_m"))
    dists = (Distribution("normal", 2.1e11, 4e9), Distribution("uniform", low=20.0, high=40.0),
             Distribution("lognormal", 6e4, 3e3))
    return RobustProblem(sampler, dists, samples=n, seed=3, sampling=sampling, depth_limit=depth_limit)


def ref_values(n: int, total: int | None = None, start: int = 0, stop: int | None = None) -> np.ndarray:
    u = ref_uniforms(3, start, n if stop is None else stop, 3, total)
    return np.column_stack([scipy.stats.norm(2.1e11, 4e9).ppf(u[:, 0]), 20.0 + 20.0 * u[:, 1],
                            lognormal_ref(6e4, 3e3).ppf(u[:, 2])])


def test_problem_values_are_the_quantiles_of_the_uniforms():
    np.testing.assert_allclose(problem(12).values(0, 12), ref_values(12), rtol=1e-12)
    np.testing.assert_allclose(problem(12).values(4, 9), ref_values(12, start=4, stop=9), rtol=1e-12)
    lhs = problem(12, "latin_hypercube")
    np.testing.assert_allclose(lhs.values(2, 12), ref_values(12, 12, 2, 12), rtol=1e-12)
    assert lhs.values(0, 12).shape == (12, 3)


def test_run_chunk_evaluates_each_sample():
    prob = problem(5)
    res = prob.run_chunk(1, 3)
    assert len(res) == 2
    for r, vals in zip(res, ref_values(5)[1:3], strict=True):
        ref = reference(small(), dict(zip(prob.sampler.paths, vals, strict=True)))
        assert r.status == "ok"
        assert r.b_max == pytest.approx(ref.b_max, rel=1e-9)


def test_problem_refusals_name_the_field():
    sampler = RigSampler(small(), ("actuators[0].kd_Ns_per_m",))
    d = (Distribution("normal", 30.0, 1.0),)
    refused(lambda: RobustProblem(sampler, d * 2, 10, 0), "parameters", exact="one distribution per parameter path")
    refused(lambda: RobustProblem(sampler, (), 10, 0), "parameters", "one distribution")
    refused(lambda: RobustProblem(RigSampler(small(), ()), (), 10, 0), "parameters",
            exact="at least one uncertain parameter is needed")
    refused(lambda: RobustProblem(sampler, d, 1, 0), "samples", exact="samples must be at least 2")
    refused(lambda: RobustProblem(sampler, d, 10, 0, "sobol"), "sampling", "sampling must be one of",
            "'latin_hypercube'")
    for bad in (0.0, -1.0, math.inf, math.nan):
        refused(lambda bad=bad: RobustProblem(sampler, d, 10, 0, depth_limit=bad), "depth_limit",
                exact="depth_limit must be finite and > 0")
    ok = RobustProblem(sampler, d, 2, 0, "latin_hypercube", depth_limit=1e-300)
    assert (ok.samples, ok.sampling, ok.depth_limit) == (2, "latin_hypercube", 1e-300)


def results_for(vals: np.ndarray, statuses: list[str]) -> list[SampleResult]:
    """Synthetic sample results: b_max = a known function of the values, zero if unstable."""
    out = []
    for i, (row, st) in enumerate(zip(vals, statuses, strict=True)):
        if st == "ok":
            out.append(SampleResult(float(row[0] / 1e8 + 3.0 * row[1] + 1e-3 * row[2]), 100.0 + i, "ok"))
        elif st == "unstable":
            out.append(SampleResult(0.0, 0.0, "unstable", "1 closed-loop pole(s) with Re >= 0"))
        else:
            out.append(SampleResult(0.0, 0.0, st, f"reason {i}"))
    return out


def hand_share(x: np.ndarray, y: np.ndarray, bins: int) -> float:
    """Var(E[y | bin of x]) / Var(y) with equal-count bins of the ranks (n divisible by bins)."""
    n = x.size
    assert n % bins == 0
    rank = np.empty(n, dtype=int)
    rank[np.lexsort((np.arange(n), x))] = np.arange(n)
    b = rank // (n // bins)
    cond = np.array([y[b == k].mean() for k in range(bins)])
    return float(np.mean((cond[b] - y.mean()) ** 2) / np.mean((y - y.mean()) ** 2))


def check_summary(out, prob, vals, res, nominal, unit):
    st = np.array([r.status for r in res])
    use = (st == "ok") | (st == "unstable")
    y = np.array([r.b_max for r in res])[use]
    X = vals[use]
    pct = out["b_max"]["percentiles"]
    assert list(pct) == ["1", "5", "50", "95", "99"]
    np.testing.assert_allclose([pct[k] for k in pct], np.percentile(y, [1, 5, 50, 95, 99]), rtol=1e-12)
    assert out["b_max"]["mean"] == pytest.approx(y.sum() / y.size, rel=1e-12)
    assert out["b_max"]["std"] == pytest.approx(math.sqrt(np.sum((y - y.mean()) ** 2) / (y.size - 1)), rel=1e-12)
    assert out["b_max"]["unit"] == unit
    assert out["nominal_b_max"] == nominal and isinstance(out["nominal_b_max"], float)
    edges, counts = np.array(out["histogram"]["edges"]), out["histogram"]["counts"]
    assert sum(counts) == y.size and len(counts) == edges.size - 1 and 10 <= len(counts) <= 50
    assert edges[0] == y.min() and edges[-1] == y.max()
    np.testing.assert_allclose(np.diff(edges), (y.max() - y.min()) / len(counts), rtol=1e-9)
    np.testing.assert_array_equal(counts, np.histogram(y, edges)[0])
    assert list(out["sensitivity"]) == list(prob.sampler.paths)
    for j, p in enumerate(prob.sampler.paths):
        s = out["sensitivity"][p]
        ranks_x, ranks_y = scipy.stats.rankdata(X[:, j]), scipy.stats.rankdata(y)
        assert s["spearman"] == pytest.approx(np.corrcoef(ranks_x, ranks_y)[0, 1], rel=1e-9)
        assert s["variance_share"] == first_order_share(X[:, j], y)
    assert (out["samples"], out["seed"], out["sampling"]) == (prob.samples, prob.seed, prob.sampling)
    assert (out["output"], out["input"]) == ("y_t", "w")
    assert out["unstable_samples"] == int(np.sum(st == "unstable"))
    assert out["failed_samples"] == int(np.sum(~use))
    return y


def test_summarise_against_numpy_statistics():
    n = 40
    prob = problem(n, depth_limit=80.0)
    vals = ref_values(n)
    statuses = ["ok"] * n
    for i in (3, 17, 29):
        statuses[i] = "unstable"
    for i in (5, 6, 8, 11, 12, 13, 14, 21, 33):
        statuses[i] = "invalid" if i % 2 else "failed"
    res = results_for(vals, statuses)
    out = summarise(prob, res, 123, "N/m")
    y = check_summary(out, prob, vals, res, 123.0, "N/m")
    assert y.size == 40 - 9 and out["unstable_samples"] == 3 and out["failed_samples"] == 9
    # the unstable samples count with b_max 0
    assert out["b_max"]["percentiles"]["1"] == 0.0
    # the distinct reasons of invalid/failed samples, sorted, at most five
    reasons = sorted(f"reason {i}" for i in (5, 6, 8, 11, 12, 13, 14, 21, 33))
    assert out["failure_reasons"] == reasons[:5]
    assert out["probability_below"] == pytest.approx(np.sum(y < 80.0) / y.size, rel=1e-12)
    assert 0 < out["probability_below"] < 1
    assert out["depth_limit"] == 80.0
    # "below" is strict: a sample exactly at the limit is not below it
    at = [SampleResult(80.0, 1.0, "ok"), SampleResult(81.0, 1.0, "ok"), SampleResult(79.0, 1.0, "ok")]
    assert summarise(problem(3, depth_limit=80.0), at, 80.0, "N/m")["probability_below"] == pytest.approx(1 / 3)


def test_summarise_without_failures_and_many_samples():
    n = 300
    prob = problem(n, sampling="latin_hypercube")
    vals = ref_values(n, n)
    res = results_for(vals, ["ok"] * n)
    out = summarise(prob, res, 0.5, "N/mm")
    check_summary(out, prob, vals, res, 0.5, "N/mm")
    assert len(out["histogram"]["counts"]) >= int(math.sqrt(n)) - 1
    assert out["failure_reasons"] == [] and out["unstable_samples"] == 0 and out["failed_samples"] == 0
    assert "probability_below" not in out and "depth_limit" not in out
    assert out["sampling"] == "latin_hypercube"
    # y is linear in each value: rank correlations of the right sign, E dominating
    sens = out["sensitivity"]
    assert sens["materials.steel.E_Pa"]["spearman"] > 0.5
    assert sens["materials.steel.E_Pa"]["variance_share"] > sens["actuators[0].kp_N_per_m"]["variance_share"]


def test_summarise_with_two_usable_samples_and_without():
    n = 6
    prob = problem(n)
    vals = ref_values(n)
    res = results_for(vals, ["failed", "ok", "invalid", "unstable", "failed", "failed"])
    out = summarise(prob, res, 1.0, "N/m")
    check_summary(out, prob, vals, res, 1.0, "N/m")
    assert out["failure_reasons"] == ["reason 0", "reason 2", "reason 4", "reason 5"]
    res = results_for(vals, ["invalid", "failed", "failed", "unstable", "failed", "invalid"])
    e = refused(lambda: summarise(prob, res, 1.0, "N/m"), "parameters", "fewer than two samples gave a b_max")
    assert str(e) == "fewer than two samples gave a b_max (reason 0; reason 1; reason 2)"
    res = [SampleResult(0.0, 0.0, "failed", "same")] * 5 + [SampleResult(1.0, 1.0, "ok")]
    e = refused(lambda: summarise(prob, res, 1.0, "N/m"), "parameters")
    assert str(e) == "fewer than two samples gave a b_max (same)"


def test_summarise_constant_b_max_or_parameter_gives_no_correlation():
    n = 8
    sampler = RigSampler(small(), ("materials.steel.E_Pa", "actuators[0].kd_Ns_per_m"))
    prob = RobustProblem(sampler, (Distribution("normal", 2.1e11, 1e9), Distribution("uniform", low=30.0, high=30.0)),
                         samples=n, seed=1)
    vals = prob.values(0, n)
    res = [SampleResult(float(v[0] / 1e11), 1.0, "ok") for v in vals]  # a b_max range well below 1
    assert 0 < np.ptp([r.b_max for r in res]) < 0.1
    sens = summarise(prob, res, 1.0, "N/m")["sensitivity"]
    assert sens["actuators[0].kd_Ns_per_m"] == {"spearman": None, "variance_share": None}
    assert sens["materials.steel.E_Pa"]["spearman"] == pytest.approx(1.0)
    flat = summarise(prob, [SampleResult(5.0, 1.0, "ok")] * n, 1.0, "N/m")
    assert flat["sensitivity"]["materials.steel.E_Pa"] == {"spearman": None, "variance_share": None}
    assert flat["b_max"]["std"] == 0.0 and flat["b_max"]["percentiles"]["50"] == 5.0


def test_samples_table_lists_every_sample():
    n = 5
    prob = problem(n)
    vals = ref_values(n)
    res = results_for(vals, ["ok", "unstable", "invalid", "ok", "failed"])
    t = samples_table(prob, res)
    assert t["columns"] == ["sample", "materials.steel.E_Pa", "actuators[0].kd_Ns_per_m", "actuators[0].kp_N_per_m",
                            "b_max", "chatter_frequency_rad_s", "status"]
    assert len(t["rows"]) == n
    for i, (row, r) in enumerate(zip(t["rows"], res, strict=True)):
        assert row[0] == i and len(row) == 7
        np.testing.assert_allclose(row[1:4], vals[i], rtol=1e-12)
        assert all(isinstance(v, float) for v in row[1:4])
        assert row[4:] == [r.b_max, r.chatter_frequency_rad_s, r.status]


# --------------------------------------------------------------------------- first-order share


@pytest.mark.parametrize(("n", "bins", "ties"), [(64, 4, False), (400, 10, False), (36, 3, False), (4, 2, False),
                                                 (3600, 30, False), (100, 5, True), (400, 10, True)])
def test_first_order_share_equals_the_binned_variance_ratio(n, bins, ties):
    """Ties in x keep the sample order (a stable sort), as the reference's lexsort does."""
    rng = np.random.default_rng(n)
    x = rng.integers(0, 3, size=n).astype(float) if ties else rng.uniform(size=n)
    y = np.sin(3 * x) + 0.3 * rng.normal(size=n)
    # the default: sqrt(n)/2 equal-count bins (at least two)
    assert first_order_share(x, y) == pytest.approx(hand_share(x, y, bins), rel=1e-12)
    assert first_order_share(x, y, bins=2) == pytest.approx(hand_share(x, y, 2), rel=1e-12)


def test_first_order_share_known_answers():
    rng = np.random.default_rng(5)
    x = rng.uniform(size=3600)
    # y = x: the between-bin variance of 30 equal-count bins of a uniform is 1 - 1/30^2
    assert first_order_share(x, x) == pytest.approx(1 - 1 / 30**2, abs=2e-3)
    assert first_order_share(x, 2 - 5 * x) == pytest.approx(1 - 1 / 30**2, abs=2e-3)
    # y independent of x: about bins/n
    y = rng.normal(size=3600)
    assert first_order_share(x, y) < 5 * 30 / 3600
    # ties in x keep the sample order within the tie (stable sort): the bins are [0,1], [2,3]
    xt = np.array([0.0, 0.0, 0.0, 0.0, 1.0])
    yt = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    groups = [np.array([1.0, 2.0, 3.0]), np.array([4.0, 5.0])]
    ref = sum(g.size * (g.mean() - 3.0) ** 2 for g in groups) / 5 / np.var(yt)
    assert first_order_share(xt, yt) == pytest.approx(ref, rel=1e-12)
    # a step on the bin boundary explains everything; never more than 1
    xs = np.arange(8.0)
    share = first_order_share(xs, (xs >= 4).astype(float))
    assert share == pytest.approx(1.0, rel=1e-12) and share <= 1.0


def test_first_order_share_undefined():
    assert first_order_share(np.arange(3.0), np.array([1.0, 2.0, 4.0])) is None
    assert first_order_share(np.arange(4.0), np.array([1.0, 2.0, 4.0, 3.0])) is not None
    assert first_order_share(np.arange(6.0), np.full(6, 2.0)) is None
    assert first_order_share(np.full(6, 2.0), np.arange(6.0)) is None


# --------------------------------------------------------------------------- sweeps


def sweep_sampler(k: int = 2) -> RigSampler:
    paths = ("actuators[0].kd_Ns_per_m", "actuators[0].kp_N_per_m", "materials.al.E_Pa")[:k]
    return RigSampler(small(), paths)


def test_sweep_shape_points_and_refusals():
    axes = ((1.0, 2.0), (10.0, 20.0, 30.0), (5.0, 6.0, 7.0, 8.0))
    prob = SweepProblem(sweep_sampler(3), axes)
    assert prob.shape == (2, 3, 4) and prob.size == 24
    for flat in range(24):
        idx = np.unravel_index(flat, (2, 3, 4))
        assert prob.point(flat) == [axes[k][idx[k]] for k in range(3)]
    one = SweepProblem(sweep_sampler(1), ((4.0,),), "tool_damping")
    assert one.shape == (1,) and one.size == 1 and one.point(0) == [4.0]
    s2 = sweep_sampler(2)
    e = refused(lambda: SweepProblem(s2, ((1.0,),)), "axes")
    assert str(e) == "a sweep takes one to three parameters, each with its values"
    refused(lambda: SweepProblem(s2, ((1.0,), (2.0,), (3.0,))), "axes")
    refused(lambda: SweepProblem(RigSampler(small(), ()), ()), "axes")
    four = RigSampler(small(), ("actuators[0].kd_Ns_per_m", "actuators[0].kp_N_per_m", "materials.al.E_Pa",
                                "materials.steel.E_Pa"))
    refused(lambda: SweepProblem(four, ((1.0,),) * 4), "axes", "one to three parameters")
    refused(lambda: SweepProblem(s2, ((1.0,), ())), "axes[1].values", exact="axis values must be finite")
    refused(lambda: SweepProblem(s2, ((1.0, math.nan), (2.0,))), "axes[0].values")
    refused(lambda: SweepProblem(s2, ((1.0,), (2.0, math.inf))), "axes[1].values")
    refused(lambda: SweepProblem(s2, ((1.0,), (2.0,)), "zeta"), "quantity", "quantity must be one of",
            "'b_max'", "'tool_damping'")


def test_sweep_b_max_points():
    desc = small()
    sampler = sweep_sampler(2)
    axes = ((20.0, 40.0), (5e4, 5e3, 7e4))
    prob = SweepProblem(sampler, axes)
    res = prob.run_chunk(1, 6)
    assert len(res) == 5
    for flat, r in zip(range(1, 6), res, strict=True):
        i, j = np.unravel_index(flat, (2, 3))
        vals = {"actuators[0].kd_Ns_per_m": axes[0][i], "actuators[0].kp_N_per_m": axes[1][j]}
        if axes[1][j] < 8e3:  # k_p well below k_s: unstable
            assert r.status == "unstable" and r.b_max == 0.0
        else:
            assert r.status == "ok"
            assert r.b_max == pytest.approx(reference(desc, vals).b_max, rel=1e-9)
    out = prob.summarise([SampleResult(1.0, 0.0, "ok"), *res], "N/m")
    assert out["values"][0][0] == 1.0 and out["values"][0][1] == 0.0 and out["values"][1][1] == 0.0
    assert out["values"][1][2] == pytest.approx(res[-1].b_max)


def test_sweep_tool_damping():
    desc = small()
    sampler = sweep_sampler(2)
    prob = SweepProblem(sampler, ((-1.0, 20.0), (6e4,)), "tool_damping")
    bad, ok = prob.run_chunk(0, 2)  # an invalid point does not end the chunk
    tool = build_rig(with_parameters(desc, {"actuators[0].kd_Ns_per_m": 20.0, "actuators[0].kp_N_per_m": 6e4})).tool_mode
    assert (ok.b_max, ok.chatter_frequency_rad_s, ok.status) == (tool.zeta, tool.omega_n_rad_s, "ok")
    assert (bad.b_max, bad.chatter_frequency_rad_s, bad.status) == (0.0, 0.0, "invalid")
    assert "kd_Ns_per_m" in bad.reason
    # no mode meets the tool criterion: a failed point
    strict = RigDescription.from_dict(small_rig_doc(mode_criterion={"base_parts": ["base"], "tool_parts": ["tool"],
                                                                    "min_energy_share": 1.0}))
    assert build_rig(strict).tool_mode is None
    r = SweepProblem(RigSampler(strict, ("actuators[0].kd_Ns_per_m",)), ((20.0,),), "tool_damping").run_chunk(0, 1)
    assert r == [SampleResult(0.0, 0.0, "failed", "no mode meets the tool-bending criterion")]


def test_sweep_summary_nesting():
    sampler = sweep_sampler(3)
    axes = ((1.0, 2.0), (10.0, 20.0, 30.0), (5.0, 6.0, 7.0, 8.0))
    prob = SweepProblem(sampler, axes)
    statuses = ["ok", "unstable", "invalid", "failed"] * 6
    res = [SampleResult(float(k) + 0.5, 1.0, st) for k, st in enumerate(statuses)]
    out = prob.summarise(res, "N/m")
    assert out["quantity"] == "b_max" and out["unit"] == "N/m"
    assert out["axes"] == [{"path": p, "values": list(ax)} for p, ax in zip(sampler.paths, axes, strict=True)]
    assert (out["output"], out["input"]) == ("y_t", "w")
    for flat in range(24):
        i, j, k = np.unravel_index(flat, (2, 3, 4))
        v = out["values"][i][j][k]
        assert out["status"][i][j][k] == statuses[flat]
        if statuses[flat] in ("ok", "unstable"):
            assert v == flat + 0.5 and type(v) is float
        else:
            assert v is None
    assert len(out["values"]) == 2 and len(out["values"][0]) == 3 and len(out["values"][0][0]) == 4
    tool = SweepProblem(sweep_sampler(1), ((1.0, 2.0, 3.0),), "tool_damping")
    out = tool.summarise([SampleResult(0.1, 1.0, "ok"), SampleResult(math.nan, 1.0, "ok"),
                          SampleResult(0.0, 0.0, "failed")], "N/m")
    assert out["quantity"] == "tool_damping" and out["unit"] == ""
    assert out["values"] == [0.1, None, None] and out["status"] == ["ok", "ok", "failed"]
    assert out["axes"] == [{"path": "actuators[0].kd_Ns_per_m", "values": [1.0, 2.0, 3.0]}]
