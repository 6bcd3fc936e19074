"""Robust b_max: sampling, the fast rig path against the generic b_max, analytic distributions."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import scipy.stats

from app.engine.core.errors import InvalidParameterError
from app.engine.stability.bmax import b_max
from app.engine.stability.robust import (
    Distribution,
    RigSampler,
    RobustProblem,
    SweepProblem,
    first_order_share,
    sample_uniforms,
    summarise,
)
from app.engine.structure.rig import RigDescription, build_rig, load_preset, with_parameters
from tests.helpers import small_rig_doc


def small() -> RigDescription:
    return RigDescription.from_dict(small_rig_doc())


def scaling_rig() -> RigDescription:
    """One material, modal damping, no actuator stiffness or feedback: K scales with E, so
    omega_r ~ sqrt(E), the modal damping 2 zeta omega_r ~ sqrt(E) and G_E(j w) =
    (E0/E) G_E0(j w sqrt(E0/E)): b_max = b_max(E0) E / E0 exactly."""
    doc = copy.deepcopy(small_rig_doc())
    doc["materials"] = {"steel": {"E_Pa": 2.1e11, "density_kg_per_m3": 7850.0}}
    for seg in doc["segments"]:
        seg["material"] = "steel"
    doc["actuators"] = [
        {"name": "a1", "input": "u", "position": {"distance_m": 0.13}, "controller": "cancelled", "tau_D_s": 2e-4},
        {"name": "a2", "input": "w", "position": {"node": 11}, "controller": "cancelled", "tau_D_s": 2e-4},
    ]
    return RigDescription.from_dict(doc)


def test_distributions_match_scipy():
    u = np.array([0.01, 0.3, 0.5, 0.9])
    n = Distribution.from_dict({"dist": "normal", "mean": 2.0, "std": 0.1}, "p")
    np.testing.assert_allclose(n.ppf(u), scipy.stats.norm.ppf(u, 2.0, 0.1), rtol=1e-14)
    ln = Distribution.from_dict({"dist": "lognormal", "mean": 5.0, "std": 1.0}, "p")
    s = np.sqrt(np.log(1 + (1 / 5) ** 2))
    ref = scipy.stats.lognorm(s=s, scale=5.0 * np.exp(-s**2 / 2))
    np.testing.assert_allclose(ln.ppf(u), ref.ppf(u), rtol=1e-12)
    assert ref.mean() == pytest.approx(5.0) and ref.std() == pytest.approx(1.0)
    tn = Distribution.from_dict({"dist": "truncated_normal", "mean": 1.0, "std": 1.0, "low": 0.5, "high": 3.0}, "p")
    x = tn.ppf(np.linspace(0.0, 1.0, 11))
    assert x.min() >= 0.5 and x.max() <= 3.0 and np.all(np.diff(x) > 0)
    un = Distribution.from_dict({"dist": "uniform", "low": -1.0, "high": 3.0}, "p")
    np.testing.assert_allclose(un.ppf(u), -1 + 4 * u)
    for bad, field in (({"dist": "normal", "mean": 1.0}, "p.std"), ({"dist": "beta"}, "p.dist"),
                       ({"dist": "uniform", "low": 2.0, "high": 1.0}, "p.high"),
                       ({"dist": "normal", "mean": 1.0, "std": 1.0, "low": 0.0}, "p.low")):
        with pytest.raises(InvalidParameterError) as e:
            Distribution.from_dict(bad, "p")
        assert e.value.field == field


def test_uniforms_do_not_depend_on_the_split():
    whole = sample_uniforms(3, 0, 50, seed=7)
    parts = np.vstack([sample_uniforms(3, a, min(50, a + 7), seed=7) for a in range(0, 50, 7)])
    np.testing.assert_array_equal(whole, parts)
    assert not np.array_equal(whole, sample_uniforms(3, 0, 50, seed=8))
    lhs = sample_uniforms(2, 0, 40, seed=7, sampling="latin_hypercube", total=40)
    for j in range(2):  # one sample per stratum
        assert sorted(np.floor(lhs[:, j] * 40).astype(int)) == list(range(40))
    np.testing.assert_array_equal(lhs[10:20], sample_uniforms(2, 10, 20, 7, "latin_hypercube", 40))


@pytest.mark.parametrize("values", [
    {},
    {"actuators[0].kd_Ns_per_m": 55.0, "actuators[0].kp_N_per_m": 4.5e4},
    {"materials.al.E_Pa": 6.0e10, "segments[1].section.b_m": 0.035, "actuators[0].ks_N_per_m": 3e4},
])
def test_fast_path_equals_generic_b_max(values):
    """The modal-sum closed loop (structure reused) against b_max of build_rig's model."""
    desc = small()
    paths = tuple(values) or ("actuators[0].kd_Ns_per_m",)
    sampler = RigSampler(desc, paths)
    vals = [values[p] for p in paths] if values else list(sampler.nominal_values())
    got = sampler.evaluate(vals)
    ref = b_max(build_rig(with_parameters(desc, dict(zip(paths, vals, strict=True)))).model, "y_t", "w")
    assert got.status == "ok"
    assert got.b_max == pytest.approx(ref.b_max, rel=1e-9)
    assert got.chatter_frequency_rad_s == pytest.approx(ref.chatter_frequency_rad_s, rel=1e-6)


def test_fast_path_seed_rig_other_channels():
    desc = load_preset("seed-rig")
    got = RigSampler(desc, ("actuators[0].kd_Ns_per_m",)).evaluate([168.06])
    ref = b_max(build_rig(desc).model, "y_t", "w")
    assert got.b_max == pytest.approx(ref.b_max, rel=1e-9)
    # the PD actuator's own input to its displacement (input inside the loop)
    got_a = RigSampler(small(), ("actuators[0].kd_Ns_per_m",), output="y_a", input="u").evaluate([30.0])
    ref_a = b_max(build_rig(small()).model, "y_a", "u")
    assert got_a.b_max == pytest.approx(ref_a.b_max, rel=1e-9)
    # velocity over force has no chatter limit: refused like the generic b_max does
    got_v = RigSampler(small(), ("actuators[0].kd_Ns_per_m",), output="dy_t", input="w").evaluate([30.0])
    assert got_v.status == "failed" and "no chatter limit" in got_v.reason


def test_unstable_samples_have_zero_b_max():
    desc = small()
    sampler = RigSampler(desc, ("actuators[0].kp_N_per_m",))
    r = sampler.evaluate([0.0])  # net stiffness -k_s at the actuator
    poles = np.linalg.eigvals(build_rig(with_parameters(desc, {"actuators[0].kp_N_per_m": 0.0})).model.A)
    assert np.any(poles.real > 0)
    assert r.status == "unstable" and r.b_max == 0.0


def test_zero_spread_gives_the_nominal_b_max():
    desc = small()
    sampler = RigSampler(desc, ("materials.steel.E_Pa", "actuators[0].kd_Ns_per_m"))
    prob = RobustProblem(sampler, (Distribution("normal", 2.1e11, 0.0), Distribution("uniform", low=30.0, high=30.0)),
                         samples=8, seed=1)
    res = prob.run_chunk(0, 8)
    nominal = b_max(build_rig(desc).model).b_max
    out = summarise(prob, res, nominal, "N/m")
    for v in out["b_max"]["percentiles"].values():
        assert v == pytest.approx(nominal, rel=1e-9)
    assert out["b_max"]["std"] == pytest.approx(0.0, abs=1e-9 * nominal)
    assert all(s["spearman"] is None for s in out["sensitivity"].values())


def test_percentiles_match_the_analytic_distribution():
    """b_max = b0 E / E0 exactly, so with E ~ normal(E0, s) b_max ~ normal(b0, b0 s / E0):
    every sample on the line, the sample percentiles where the analytic ones are (Latin
    hypercube: each percentile within a stratum or two), Spearman 1, variance share ~1."""
    desc = scaling_rig()
    E0, s = 2.1e11, 6e9
    b0 = b_max(build_rig(desc).model).b_max
    n = 200
    sampler = RigSampler(desc, ("materials.steel.E_Pa", "actuators[1].tau_D_s"))
    prob = RobustProblem(sampler, (Distribution("normal", E0, s), Distribution("uniform", low=1e-4, high=3e-4)),
                         samples=n, seed=11, sampling="latin_hypercube", depth_limit=b0 * (1 - s / E0))
    res = prob.run_chunk(0, n)
    E = prob.values(0, n)[:, 0]
    np.testing.assert_allclose([r.b_max for r in res], b0 * E / E0, rtol=1e-8)
    out = summarise(prob, res, b0, "N/m")
    dist = scipy.stats.norm(b0, b0 * s / E0)
    for q, v in out["b_max"]["percentiles"].items():
        assert abs(dist.cdf(v) - float(q) / 100) < 2.0 / n, q
    assert out["b_max"]["mean"] == pytest.approx(b0, rel=2e-3 * s / E0 * 10)
    assert out["b_max"]["std"] == pytest.approx(b0 * s / E0, rel=0.05)
    assert out["probability_below"] == pytest.approx(dist.cdf(b0 * (1 - s / E0)), abs=2.0 / n)
    sens = out["sensitivity"]
    assert sens["materials.steel.E_Pa"]["spearman"] == pytest.approx(1.0)
    assert sens["materials.steel.E_Pa"]["variance_share"] > 0.9
    assert abs(sens["actuators[1].tau_D_s"]["spearman"]) < 0.2  # the cancelled actuator's filter: no effect
    assert sens["actuators[1].tau_D_s"]["variance_share"] < 0.15
    assert sum(out["histogram"]["counts"]) == n
    assert out["histogram"]["edges"][0] == pytest.approx(min(r.b_max for r in res))


def test_first_order_share_of_a_known_function():
    rng = np.random.default_rng(0)
    x1, x2 = rng.normal(size=4000), rng.normal(size=4000)
    y = x1 + 0.5 * x2  # shares 0.8 and 0.2
    assert first_order_share(x1, y) == pytest.approx(0.8, abs=0.03)
    assert first_order_share(x2, y) == pytest.approx(0.2, abs=0.03)


def test_sweep_over_two_parameters_equals_pointwise_b_max():
    desc = small()
    sampler = RigSampler(desc, ("actuators[0].kd_Ns_per_m", "actuators[0].kp_N_per_m"))
    prob = SweepProblem(sampler, ((20.0, 40.0), (5e4, 6e4, 7e4)))
    res = prob.run_chunk(0, prob.size)
    out = prob.summarise(res, "N/m")
    assert np.array(out["values"]).shape == (2, 3)
    ref = b_max(build_rig(with_parameters(desc, {"actuators[0].kd_Ns_per_m": 40.0,
                                                 "actuators[0].kp_N_per_m": 6e4})).model).b_max
    assert out["values"][1][1] == pytest.approx(ref, rel=1e-9)
    tool = SweepProblem(sampler, ((20.0,), (6e4,)), "tool_damping").run_chunk(0, 1)[0]
    assert tool.b_max == pytest.approx(build_rig(with_parameters(desc, {"actuators[0].kd_Ns_per_m": 20.0})).tool_mode.zeta)
    with pytest.raises(InvalidParameterError):
        SweepProblem(sampler, ((1.0,),))


def test_an_integer_parameter_takes_integral_values_only():
    """A sensor's node is an integer in the rig: an integral value moves the sensor (b_max as
    the generic b_max of the rig built with that node), any other is refused naming the path
    (it used to be written as a float, which the rig refuses with "11.0 is outside the
    structure", for every sample)."""
    desc = small()
    path = "sensors[1].position.node"
    sampler = RigSampler(desc, (path,))
    nominal = int(sampler.nominal_values()[0])
    moved = nominal - 1
    got = sampler.evaluate([float(moved)])
    ref = b_max(build_rig(with_parameters(desc, {path: moved})).model, "y_t", "w")
    assert got.status == "ok" and got.b_max == pytest.approx(ref.b_max, rel=1e-9)
    assert got.b_max != pytest.approx(b_max(build_rig(desc).model, "y_t", "w").b_max, rel=1e-6)
    bad = sampler.evaluate([moved + 0.5])
    assert bad.status == "invalid"
    assert bad.reason == f"parameter {path!r} is an integer in the rig (a node number or a count); {moved + 0.5:g} is not"
    with pytest.raises(InvalidParameterError) as exc:
        sampler.with_values([moved + 0.5])
    assert exc.value.field == path
