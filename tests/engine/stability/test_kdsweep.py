"""The design page's K_D sweep (issue 11) against independent computations:
a direct eig of A(K_D), the generic b_max of the closed loop at that K_D, the engine's
frequency response of rig.with_kd(K_D), and pd_optimum's figures."""

from __future__ import annotations

import numpy as np
import pytest

from app.engine.core.errors import InvalidParameterError
from app.engine.core.frequency import frequency_response
from app.engine.stability.bmax import b_max
from app.engine.stability.kdsweep import KDSweep, kd_sweep
from app.engine.stability.pdopt import pd_optimum
from app.engine.structure.rig import RigModel, build_rig, load_preset


@pytest.fixture(scope="module")
def rig() -> RigModel:
    return build_rig(load_preset("seed-rig"))


@pytest.fixture(scope="module")
def sweep(rig: RigModel) -> KDSweep:
    return kd_sweep(rig, points=31)


def test_grid_holds_the_named_gains_and_their_pd_optimum_figures(rig: RigModel, sweep: KDSweep) -> None:
    opt = pd_optimum(rig)
    kd = sweep.kd_Ns_per_m
    assert np.all(np.diff(kd) > 0) and kd.size == 34
    for k in (opt.kd_base, opt.kd_opt, opt.kd_for_max_b_max):
        assert k in kd
    np.testing.assert_allclose([sweep.b_max_base, sweep.b_max_at_opt, sweep.b_max_max],
                               [opt.b_max_base, opt.b_max_at_opt, opt.b_max_max], rtol=1e-9)
    # the damping maximum of the grid sits at the continuous optimum, b_max's at its own
    assert kd[int(np.argmax(sweep.tool_zeta))] == opt.kd_opt
    assert kd[int(np.argmax(sweep.b_max))] == opt.kd_for_max_b_max
    np.testing.assert_allclose(sweep.tool_zeta[list(kd).index(opt.kd_opt)], opt.zeta_opt, rtol=1e-9)
    assert sweep.labels.count("tool_bending") == 1 and sweep.labels.count("pitching") == 1


@pytest.mark.parametrize("i", [0, 9, 20, 33])
def test_poles_are_the_eigenvalues_of_A_at_each_gain(rig: RigModel, sweep: KDSweep, i: int) -> None:
    A0, A1 = rig.kd_affine()
    K = sweep.kd_Ns_per_m[i]
    A = A0 + K * A1
    eig = np.linalg.eigvals(A)
    band = eig[np.abs(eig) <= sweep.radius_rad_s]
    got = sweep.poles[i]
    assert got.size == band.size
    # a backward-stable eig is itself only accurate to about eps ||A|| (||A|| ~ 1e10 here:
    # the rig's stiff high modes), which exceeds 1e-8 |p| for the slow real poles
    eig_error = 10 * np.finfo(float).eps * np.linalg.norm(A, 2)
    for p in got:
        assert np.min(np.abs(eig - p)) <= max(1e-8 * abs(p), eig_error)
    # the tool branch is the one continued from the classified tool mode at the base K_D
    j = sweep.labels.index("tool_bending")
    np.testing.assert_allclose(sweep.tool_zeta[i], -got[j].real / abs(got[j]), rtol=1e-12)


@pytest.mark.parametrize("i", [3, 27])
def test_b_max_and_frf_equal_the_generic_ones_of_the_closed_loop(rig: RigModel, sweep: KDSweep, i: int) -> None:
    sys = rig.with_kd(float(sweep.kd_Ns_per_m[i]))
    ref = b_max(sys, "y_t", "w")
    np.testing.assert_allclose(sweep.b_max[i], ref.b_max, rtol=1e-7)
    np.testing.assert_allclose(sweep.chatter_frequency_rad_s[i], ref.chatter_frequency_rad_s, rtol=1e-5)
    G = frequency_response(sys, sweep.frf_omega_rad_s, outputs=["y_t"], inputs=["w"])[0, 0]
    np.testing.assert_allclose(sweep.frf[i], G, rtol=1e-8, atol=1e-12 * np.max(np.abs(G)))


def test_lobe_envelope_never_drops_below_b_max_and_touches_it(sweep: KDSweep) -> None:
    for i in range(sweep.kd_Ns_per_m.size):
        env = sweep.lobe_b_lim[i]
        assert np.all(env[np.isfinite(env)] >= sweep.b_max[i] * (1 - 1e-9))
        assert np.nanmin(np.where(np.isfinite(env), env, np.nan)) <= 1.05 * sweep.b_max[i]


def test_to_dict_is_json_ready_and_refusals_name_the_field(rig: RigModel, sweep: KDSweep) -> None:
    import json

    d = sweep.to_dict()
    json.dumps(d, allow_nan=False)
    assert len(d["frf"]["real"]) == len(d["kd_Ns_per_m"]) == len(d["lobes"]["b_lim"])
    for kw, field in (({"points": 2}, "points"), ({"frf_points": 3}, "frf_points"), ({"kd_min": 5.0, "kd_max": 5.0}, "kd_max"),
                      ({"radius_rad_s": -1.0}, "radius_rad_s")):
        with pytest.raises(InvalidParameterError) as e:
            kd_sweep(rig, **kw)
        assert e.value.field == field
