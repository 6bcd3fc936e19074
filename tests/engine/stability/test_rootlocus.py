"""Root loci against direct eigenvalue solves, analytic loci and independent zeros."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.signal

from app.engine.core.errors import InvalidParameterError, UnknownChannelError
from app.engine.core.statespace import StateSpace
from app.engine.stability.rootlocus import (
    affine_root_locus,
    model_root_locus,
    rank_one_factor,
    transmission_zeros,
)
from tests.engine.stability.test_stability import published


def direct_poles(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: float, k: float) -> np.ndarray:
    return np.linalg.eigvals(A - k / (1 + k * D) * np.outer(B, C))


def assert_same_sets(got: np.ndarray, ref: np.ndarray, rtol: float) -> None:
    from scipy.optimize import linear_sum_assignment

    d = np.abs(got[:, None] - ref[None, :])
    r, c = linear_sum_assignment(d)
    rel = d[r, c] / np.maximum(np.abs(ref[c]), 1.0)
    assert rel.max() <= rtol, rel.max()


def test_model_locus_matches_direct_eig_at_every_gain_and_ends_on_zeros() -> None:
    sys = published("eq_5_20_identified")
    L = model_root_locus(sys, "u", "dy_a", 0.0, 200.0, 300, check_gains=None)
    b, c = sys.B[:, 0], sys.C[2, :]
    for k, row in zip(L.gains, L.poles, strict=True):
        assert_same_sets(row, direct_poles(sys.A, b, c, 0.0, k), 1e-9)
    assert L.direct_check_max_rel_error <= 1e-9 and L.direct_check_gains == L.gains.size
    assert L.direct_check_tolerance_ratio <= 1.0
    # branches are continuous: small steps, and each pole's nearest predecessor is its own
    # except where two branches meet (their distance below their step: break-in/away)
    for i in range(1, L.gains.size):
        prev, cur = L.poles[i - 1], L.poles[i]
        step = np.abs(cur - prev)
        assert np.all(step <= 0.1 * np.maximum(np.maximum(np.abs(prev), np.abs(cur)), 1.0) + 1e-12)
        d = np.abs(cur[:, None] - prev[None, :])
        for j in np.flatnonzero(np.argmin(d, axis=1) != np.arange(cur.size)):
            other = int(np.argmin(d[j]))
            assert abs(cur[j] - cur[other]) <= 2 * max(step[j], step[other]), (i, j, other)
    # the zeros (independent: roots of the transfer-function numerator)
    num, _ = scipy.signal.ss2tf(sys.A, sys.B[:, [0]], sys.C[[2], :], np.zeros((1, 1)))
    ref = np.roots(np.trim_zeros(num[0], "f"))
    assert_same_sets(L.zeros, ref, 1e-8)
    # pinning: at very high gain the finite branches sit on the zeros
    far = model_root_locus(sys, "u", "dy_a", 0.0, 1e7, 60, check_gains=5)
    last = far.poles[-1]
    for z in L.zeros:
        assert np.min(np.abs(last - z)) < 1e-3 * max(abs(z), 1.0)


def test_break_away_point_is_refined_and_exact() -> None:
    # G = 1 / ((s + 1)(s + 3)), u = -k y: poles -2 +- sqrt(1 - k), break-away at k = 1
    A = np.array([[0.0, 1.0], [-3.0, -4.0]])
    sys = StateSpace.from_arrays(A, [[0.0], [1.0]], [[1.0, 0.0]], inputs=["u"], outputs=["y"])
    L = model_root_locus(sys, "u", "y", 0.0, 5.0, 11, check_gains=None)
    assert L.inserted_gains > 0
    near = L.gains[(L.gains > 0.5) & (L.gains < 1.5)]
    assert near.size > 2  # refined around the break-away point
    for k, row in zip(L.gains, L.poles, strict=True):
        ref = -2 + np.sqrt(complex(1 - k)) * np.array([1, -1])
        # a double root is only sqrt(eps)-conditioned: 1e-7 there, 1e-9 elsewhere
        assert_same_sets(row, ref, 1e-7 if abs(k - 1) < 1e-3 else 1e-9)


def test_feedthrough_loop_and_refusals() -> None:
    A = np.array([[-1.0, 2.0], [-3.0, -4.0]])
    B = np.array([[1.0], [0.5]])
    C = np.array([[0.3, 1.0]])
    sys = StateSpace.from_arrays(A, B, C, [[0.5]], inputs=["u"], outputs=["y"])
    L = model_root_locus(sys, "u", "y", 0.0, 50.0, 80, check_gains=None)
    for k, row in zip(L.gains, L.poles, strict=True):
        assert_same_sets(row, direct_poles(A, B[:, 0], C[0], 0.5, k), 1e-9)
    # as k -> inf the poles tend to eig(A - B C / D), the zeros
    assert_same_sets(L.zeros, np.linalg.eigvals(A - B @ C / 0.5), 1e-9)
    with pytest.raises(InvalidParameterError) as exc:
        model_root_locus(sys, "u", "y", -10.0, 10.0, 50)  # 1 + k D = 0 at k = -2
    assert exc.value.field == "gain_max"
    with pytest.raises(UnknownChannelError):
        model_root_locus(sys, "w", "y")
    with pytest.raises(InvalidParameterError) as exc:
        model_root_locus(sys, "u", "y", 5.0, 1.0)
    assert exc.value.field == "gain_max"


def test_rank_one_factor_and_zeros_of_a_known_channel() -> None:
    rng = np.random.default_rng(3)
    b, c = rng.normal(size=6), rng.normal(size=6)
    fb, fc = rank_one_factor(np.outer(b, c))
    np.testing.assert_allclose(np.outer(fb, fc), np.outer(b, c), atol=1e-14)
    assert rank_one_factor(rng.normal(size=(6, 6))) is None
    # (s + 2)(s + 5) / ((s+1)(s+3)(s+4)) in controllable canonical form
    den = np.poly([-1, -3, -4])
    num = np.poly([-2, -5])
    A, B, C, D = scipy.signal.tf2ss(num, den)
    np.testing.assert_allclose(np.sort_complex(transmission_zeros(A, B[:, 0], C[0], float(D[0, 0]))),
                               [-5, -2], rtol=1e-10)


def test_rig_locus_direct_eig_and_tool_branch(seed_rig) -> None:
    A0, A1 = seed_rig.kd_affine()
    kd = seed_rig.kd_base_Ns_per_m
    gains = np.unique(np.concatenate([np.linspace(0.0, 6 * kd, 8), [kd]]))
    L = affine_root_locus(A0, A1, gains, gain_name="kd_Ns_per_m", radius_rad_s=5000.0, check_gains=None,
                          refine=False)
    assert L.direct_check_gains == L.gains.size
    # 1e-9 relative, or 10 x the direct eig's own error bound where that is larger (at
    # high K_D the pitching pole's bound eps ||A|| kappa / |p| is ~6e-9 on this rig)
    assert L.direct_check_tolerance_ratio <= 1.0
    assert L.direct_check_max_rel_error <= 1e-7
    # independent: numpy.linalg.eigvals of A0 + K A1 at several returned gains (ends, K_D
    # base, interior), matched one-to-one to the returned poles; 1e-7 relative (the same
    # allowance as above, where the pitching pole's own eig error bound reaches ~6e-9)
    assert L.poles.shape[1] == A0.shape[0]
    for i in sorted({0, 1, L.gains.size // 2, int(np.argmin(np.abs(L.gains - kd))), L.gains.size - 1}):
        assert_same_sets(L.poles[i], np.linalg.eigvals(A0 + L.gains[i] * A1), 1e-7)
    from app.engine.stability.rootlocus import label_branches

    tool = seed_rig.tool_mode.pole
    L = label_branches(L, kd, {"tool_bending": complex(tool.real, abs(tool.imag))})
    br = L.branch("tool_bending")
    # K_D = 0: the branch starts on an open-loop pole
    assert np.min(np.abs(L.open_loop_poles - br[0])) < 1e-9 * abs(br[0])
    assert np.all(br.imag > 0)
    d = L.to_dict()
    assert any(b["label"] == "tool_bending" for b in d["branches"])
    assert len(d["branches"]) < L.poles.shape[1]  # only the branches inside the radius


@pytest.fixture(scope="module")
def seed_rig():
    from app.engine.structure.rig import build_rig, load_preset

    return build_rig(load_preset("seed-rig"))


def test_rig_1000_gain_sweep_agrees_with_eig(seed_rig) -> None:
    # the benchmark's sweep (1000 K_D values); 50 spread gains checked by a direct eig
    A0, A1 = seed_rig.kd_affine()
    gains = np.linspace(0.0, 5 * seed_rig.kd_base_Ns_per_m, 1000)
    L = affine_root_locus(A0, A1, gains, radius_rad_s=5000.0, check_gains=50)
    assert L.gains.size >= 1000 and L.direct_check_gains == 50
    # the engine's stated accuracy: each pole within max(1e-9, 10 x the direct eig's own bound
    # eps ||A|| kappa / |p|) of the eig (ratio <= 1); that bound reaches ~6e-9 for the pitching
    # pole at high K_D, so the largest relative error is allowed 1e-7, as above
    assert L.direct_check_tolerance_ratio <= 1.0
    assert L.direct_check_max_rel_error <= 1e-7


@pytest.mark.parametrize("gains", [[1.9, 2.0], [0.0, 1.0, 2.0]])
def test_a_gain_where_a_branch_meets_a_cancelled_pole_is_reached_by_bounded_halving(gains: list[float]) -> None:
    """(s+1)(s+2)(s+3) with the zero of c = [3, 1, 0] at -3: at K = 2 one branch meets the
    cancelled pole -3 and another reaches 0 (det(sI - A0 - 2 b c) = (s+3)^2 s). Continuation
    fails from every gain near 2; the halving must stop at the depth limit and fall back to a
    dense eig (it restarted at depth 0 after each accepted midpoint: 12,468 gains for [1.9, 2])."""
    A0 = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-6.0, -11.0, -6.0]])
    b, c = np.array([0.0, 0.0, 1.0]), np.array([3.0, 1.0, 0.0])
    rl = affine_root_locus(A0, np.outer(b, c), gains)
    assert rl.gains.size < 200  # 2**7 leaves per interval at most, and far fewer here
    np.testing.assert_allclose(rl.gains[-1], 2.0)
    got = np.sort_complex(rl.poles[-1])
    np.testing.assert_allclose(got.real, [-3.0, -3.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(got.imag, 0.0, atol=1e-6)
