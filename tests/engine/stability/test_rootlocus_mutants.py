"""Root-locus behaviours pinned by small models with known loci (issue 18, docs/testing.md):
closed-loop poles against a direct eig of the feedback law written out here, branch
continuity, the repeated-pole deflation, the dense fallback, labels, the JSON shape, the gain
grid and every refusal with its field and message.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.optimize
import scipy.signal

from app.engine.core.errors import InvalidParameterError, NonFiniteError, NotConvergedError
from app.engine.core.statespace import StateSpace
from app.engine.stability.rootlocus import (
    MAX_GAINS,
    RankOneLoop,
    RootLocus,
    _gain_grid,
    _Tracker,
    affine_root_locus,
    label_branches,
    model_root_locus,
    rank_one_factor,
    transmission_zeros,
)


def same_set_error(got: np.ndarray, ref: np.ndarray) -> float:
    d = np.abs(got[:, None] - ref[None, :])
    r, c = scipy.optimize.linear_sum_assignment(d)
    return float(np.max(d[r, c] / np.maximum(np.abs(ref[c]), 1.0)))


def closed_loop(A: np.ndarray, b: np.ndarray, c: np.ndarray, d: float, k: float) -> np.ndarray:
    """u = -k y, y = c x + d u  =>  u = -k c x / (1 + k d)."""
    return np.linalg.eigvals(A - np.outer(b, c) * k / (1.0 + k * d))


def two_mode_sys(d: float = 0.0) -> StateSpace:
    """Two lightly damped modes (10 and 30 rad/s) with a zero pair between them."""
    num = np.poly([-0.5 + 20j, -0.5 - 20j]) * 50.0
    den = np.polymul(np.poly([-0.2 + 10j, -0.2 - 10j]), np.poly([-0.6 + 30j, -0.6 - 30j]))
    A, B, C, _ = scipy.signal.tf2ss(num, den)
    return StateSpace.from_arrays(A, B, C, [[d]], inputs=["u"], outputs=["y"])


def assert_continuous(L: RootLocus) -> None:
    """Consecutive rows: the optimal assignment of each row to the previous is the identity,
    except between branches that are within their own step of each other."""
    for i in range(1, L.gains.size):
        prev, cur = L.poles[i - 1], L.poles[i]
        r, c = scipy.optimize.linear_sum_assignment(np.abs(cur[:, None] - prev[None, :]))
        for j, jp in zip(r, c, strict=True):
            if j != jp:
                assert abs(cur[j] - cur[jp]) <= 2 * max(abs(cur[j] - prev[j]), abs(cur[jp] - prev[jp])) + 1e-12


@pytest.mark.parametrize("d", [0.0, 0.02, -0.01])
def test_model_locus_is_the_feedback_law_at_every_gain(d: float) -> None:
    sys = two_mode_sys(d)
    L = model_root_locus(sys, "u", "y", 0.0, 40.0, 40, check_gains=None)
    b, c = sys.B[:, 0], sys.C[0]
    assert L.gains[0] == 0.0 and L.gains[-1] == 40.0
    for k, row in zip(L.gains, L.poles, strict=True):
        assert same_set_error(row, closed_loop(sys.A, b, c, d, k)) < 1e-9
    assert same_set_error(L.poles[0], np.linalg.eigvals(sys.A)) < 1e-12
    assert same_set_error(L.open_loop_poles, np.linalg.eigvals(sys.A)) < 1e-12
    assert list(np.sort(L.open_loop_poles.imag)) == sorted(L.open_loop_poles.imag)
    assert_continuous(L)
    assert L.gain_name == "k" and L.labels == (None,) * 4
    assert L.direct_check_gains == L.gains.size and 0.0 <= L.direct_check_tolerance_ratio <= 1.0
    assert L.direct_check_max_rel_error <= 1e-9
    # the zeros: -0.5 +- 20j without feedthrough; eig(A - b c / d) with one
    ref = np.array([-0.5 + 20j, -0.5 - 20j]) if d == 0 else np.linalg.eigvals(sys.A - np.outer(b, c) / d)
    assert same_set_error(L.zeros, ref) < 1e-9


def test_a_gain_range_away_from_zero_starts_on_the_locus() -> None:
    sys = two_mode_sys()
    L = model_root_locus(sys, "u", "y", 5.0, 9.0, 5, check_gains=None)
    np.testing.assert_allclose(L.gains[[0, -1]], [5.0, 9.0])
    for k, row in zip(L.gains, L.poles, strict=True):
        assert same_set_error(row, closed_loop(sys.A, sys.B[:, 0], sys.C[0], 0.0, k)) < 1e-9
    # the same branch order as a sweep from zero (continued from the open-loop poles)
    full = model_root_locus(sys, "u", "y", 0.0, 9.0, 10, check_gains=None)
    i = int(np.argmin(np.abs(full.gains - 5.0)))
    np.testing.assert_allclose(L.poles[0], full.poles[i], rtol=1e-9)
    neg = model_root_locus(sys, "u", "y", -3.0, -1.0, 5, check_gains=None)
    for k, row in zip(neg.gains, neg.poles, strict=True):
        assert same_set_error(row, closed_loop(sys.A, sys.B[:, 0], sys.C[0], 0.0, k)) < 1e-9


def test_default_gain_range_and_checked_gains() -> None:
    sys = two_mode_sys()
    L = model_root_locus(sys, "u", "y")
    assert L.gains[0] == 0.0 and L.gains[-1] == 1.0
    assert L.gains.size == 200 + L.inserted_gains
    np.testing.assert_allclose(np.setdiff1d(np.linspace(0.0, 1.0, 200), L.gains), [])
    assert L.direct_check_gains == 25
    few = model_root_locus(sys, "u", "y", 0.0, 1.0, 10, check_gains=3)
    assert few.direct_check_gains == 3


def test_repeated_open_loop_pole_stays_at_every_gain() -> None:
    # two uncoupled copies of the pole -1 (semi-simple): a rank-one loop moves one combination
    A = np.diag([-1.0, -1.0, -4.0])
    b = np.array([1.0, 2.0, 1.0])
    c = np.array([1.0, 0.5, 1.0])
    sys = StateSpace.from_arrays(A, b[:, None], c[None, :], inputs=["u"], outputs=["y"])
    L = model_root_locus(sys, "u", "y", 0.0, 10.0, 21, check_gains=None)
    for k, row in zip(L.gains, L.poles, strict=True):
        assert same_set_error(row, closed_loop(A, b, c, 0.0, k)) < 1e-9
    fixed = np.abs(L.poles + 1.0).min(axis=1)
    assert np.all(fixed < 1e-12)  # one pole sits at -1 throughout
    assert_continuous(L)
    assert L.fallback_gains == 0  # continued by the secular equation, not by dense eig
    # g(s) = (1 * 1 + 2 * 0.5) / (s + 1) + 1 / (s + 4): one active copy of -1 with residue 2
    loop = RankOneLoop.build(A, b, c)
    order = np.argsort(loop.lam.real)
    np.testing.assert_allclose(loop.lam[order], [-4.0, -1.0], atol=1e-14)
    np.testing.assert_allclose(loop.r[order], [1.0, 2.0], rtol=1e-12)
    np.testing.assert_allclose(loop.fixed, [-1.0], atol=1e-14)
    assert loop.n == 3


def test_break_away_and_break_in_are_refined_and_tracked() -> None:
    # G = (s + 4) / ((s + 1)(s + 2)): break-away between -1 and -2, break-in left of -4
    A, B, C, _ = scipy.signal.tf2ss([1.0, 4.0], np.poly([-1.0, -2.0]))
    sys = StateSpace.from_arrays(A, B, C, inputs=["u"], outputs=["y"])
    L = model_root_locus(sys, "u", "y", 0.0, 30.0, 16, check_gains=None)
    assert L.inserted_gains > 0 and L.gains.size == 16 + L.inserted_gains
    assert np.all(np.diff(L.gains) > 0)
    for k, row in zip(L.gains, L.poles, strict=True):
        # s^2 + (3 + k) s + 2 + 4 k = 0
        ref = np.roots([1.0, 3.0 + k, 2.0 + 4.0 * k])
        disc = (3.0 + k) ** 2 - 4 * (2.0 + 4.0 * k)
        assert same_set_error(row, ref) < (1e-6 if abs(disc) < 1e-2 else 1e-9)
    assert same_set_error(L.zeros, np.array([-4.0])) < 1e-12


def test_unrefined_affine_locus_inserts_no_gain() -> None:
    A0 = np.array([[0.0, 1.0], [-3.0, -4.0]])
    A1 = np.outer([0.0, 1.0], [-1.0, 0.0])
    gains = np.linspace(0.0, 5.0, 6)
    L = affine_root_locus(A0, A1, gains, refine=False, check_gains=None)
    assert L.inserted_gains == 0
    np.testing.assert_array_equal(L.gains, gains)
    R = affine_root_locus(A0, A1, gains, check_gains=None)
    assert R.inserted_gains > 0
    for k, row in zip(R.gains, R.poles, strict=True):
        assert same_set_error(row, np.linalg.eigvals(A0 + k * A1)) < 1e-7
    assert R.gain_name == "K" and R.radius_rad_s is None


def test_affine_locus_zeros_from_the_factor_or_the_given_channel() -> None:
    A0 = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [-6.0, -11.0, -6.0]])
    b = np.array([0.0, 0.0, 1.0])
    c = np.array([3.0, 1.0, 0.0])  # zero at -3 (it cancels the pole -3; at K = 2 a branch meets it)
    L = affine_root_locus(A0, np.outer(b, c), np.linspace(0.0, 1.5, 4), gain_name="kd", check_gains=2)
    assert same_set_error(L.zeros, np.array([-3.0])) < 1e-10
    assert L.gain_name == "kd" and L.direct_check_gains == 2
    c2 = np.array([2.0, 3.0, 1.0])  # zeros at -1, -2
    L2 = affine_root_locus(A0, np.outer(b, c), np.linspace(0.0, 1.5, 4), zeros_of=(b, c2))
    assert same_set_error(L2.zeros, np.array([-1.0, -2.0])) < 1e-10
    assert same_set_error(L2.open_loop_poles, np.array([-1.0, -2.0, -3.0])) < 1e-12


def test_rank_two_update_falls_back_to_dense_eig_per_gain() -> None:
    A0 = np.diag([-1.0, -2.0, -3.0])
    A1 = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -0.5]])
    gains = np.linspace(0.0, 3.0, 61)
    L = affine_root_locus(A0, A1, gains, radius_rad_s=50.0)
    np.testing.assert_array_equal(L.gains, gains)
    for k, row in zip(gains, L.poles, strict=True):
        assert same_set_error(row, np.linalg.eigvals(A0 + k * A1)) < 1e-12
    assert_continuous(L)
    # past k = 0.5 the pair is complex (-1.5 +- j sqrt(k^2 - 1/4)): each column keeps its half-plane
    steps = np.abs(np.diff(L.poles, axis=0))
    assert np.all(steps <= 0.5 * np.maximum(np.abs(L.poles[1:]), 1.0))
    assert np.all(np.abs(np.diff(np.sign(L.poles[gains > 0.6].imag), axis=0)) == 0)
    assert L.fallback_gains == gains.size and L.direct_check_gains == gains.size
    assert L.inserted_gains == 0 and L.zeros.size == 0 and L.radius_rad_s == 50.0
    assert same_set_error(L.open_loop_poles, np.array([-1.0, -2.0, -3.0])) < 1e-15


def test_affine_refusals() -> None:
    A0 = np.diag([-1.0, -2.0])
    A1 = np.outer([1.0, 1.0], [1.0, 0.0])
    with pytest.raises(InvalidParameterError, match="^gains must be strictly ascending$") as exc:
        affine_root_locus(A0, A1, [0.0, 1.0, 1.0])
    assert exc.value.field == "gains"
    with pytest.raises(InvalidParameterError, match="the gain is too large for this model") as exc:
        affine_root_locus(A0, A1, [0.0, 1e160])
    assert exc.value.field == "kd_max"


def test_no_op_loop_keeps_the_open_loop_poles() -> None:
    A = np.array([[0.0, 1.0], [-4.0, -0.4]])
    sys = StateSpace.from_arrays(A, [[0.0, 1.0], [0.0, 1.0]], [[1.0, 0.0]], inputs=["none", "u"], outputs=["y"])
    L = model_root_locus(sys, "none", "y", 0.0, 3.0, 4, radius_rad_s=7.0)
    lam = np.linalg.eigvals(A)
    assert L.poles.shape == (4, 2)
    for row in L.poles:
        np.testing.assert_allclose(row, lam)
    assert L.zeros.size == 0 and L.gain_name == "k" and L.radius_rad_s == 7.0
    assert (L.direct_check_gains, L.inserted_gains, L.fallback_gains) == (0, 0, 0)
    np.testing.assert_array_equal(L.gains, [0.0, 1.0, 2.0, 3.0])
    np.testing.assert_allclose(np.sort_complex(L.open_loop_poles), np.sort_complex(lam))
    assert L.direct_check_max_rel_error == 0.0 and L.direct_check_tolerance_ratio == 0.0
    assert L.labels == (None, None)


@pytest.mark.parametrize(("args", "error", "field", "message"), [
    ((float("nan"), 1.0, 5), NonFiniteError, "gain_min", "^gain_min must be finite$"),
    ((0.0, float("inf"), 5), NonFiniteError, "gain_max", "^gain_max must be finite$"),
    ((1.0, 1.0, 5), InvalidParameterError, "gain_max", "^gain_max must be greater than gain_min$"),
    ((1e6, 1e6 + 1e-7, 5), InvalidParameterError, "gain_max",
     "^the gain range is too narrow to resolve in floating point$"),
    ((0.0, 1.0, 1), InvalidParameterError, "points", f"^points must be between 2 and {MAX_GAINS // 2}$"),
    ((0.0, 1.0, MAX_GAINS // 2 + 1), InvalidParameterError, "points", "^points must be between"),
    ((-60.0, 0.0, 5), InvalidParameterError, "gain_max",
     r"^1 \+ k D = 0 at k = -50 inside the gain range: the loop has no solution there$"),
    ((-50.0, 0.0, 5), InvalidParameterError, "gain_max", r"^1 \+ k D = 0 at k = -50 "),
    ((-70.0, -50.0, 5), InvalidParameterError, "gain_max", r"^1 \+ k D = 0 at k = -50 "),
])
def test_model_locus_refusals(args, error, field, message) -> None:  # noqa: ANN001
    with pytest.raises(error, match=message) as exc:
        model_root_locus(two_mode_sys(0.02), "u", "y", *args)
    assert exc.value.field == field


def test_a_gain_too_large_for_the_model_is_refused() -> None:
    sys = two_mode_sys()
    size = np.abs(sys.A).max() + 1e200 * np.abs(sys.B).max() * np.abs(sys.C).max()  # ||A|| + k ||b|| ||c||
    text = f"{size:.3g}".replace("+", r"\+")
    with pytest.raises(InvalidParameterError, match=f"^the closed-loop matrix at the largest gain has entries of "
                       f"order {text}: the gain is too large for this model$") as exc:
        model_root_locus(sys, "u", "y", 0.0, 1e200, 5)
    assert exc.value.field == "gain_max"
    # the largest loop gain may be at the first gain of the range
    with pytest.raises(InvalidParameterError, match="the gain is too large for this model"):
        model_root_locus(sys, "u", "y", -1e200, 0.0, 2)
    # with a feedthrough d the loop gain k / (1 + k d) stays below 1 / d: no refusal
    assert model_root_locus(two_mode_sys(0.02), "u", "y", 0.0, 1e200, 3, check_gains=1).gains[-1] == 1e200


def test_gain_range_bounds_accepted() -> None:
    sys = two_mode_sys(0.02)
    assert model_root_locus(sys, "u", "y", 0.0, 1.0, 2, check_gains=1).gains.size >= 2
    # just narrow enough: 1e-12 of the larger bound
    L = model_root_locus(sys, "u", "y", 1.0, 1.0 + 2e-12, 2, check_gains=1)
    assert L.gains[-1] > L.gains[0]
    # the singular gain just outside the range
    L = model_root_locus(sys, "u", "y", -49.0, 0.0, 5, check_gains=None)
    for k, row in zip(L.gains, L.poles, strict=True):
        assert same_set_error(row, closed_loop(sys.A, sys.B[:, 0], sys.C[0], 0.02, k)) < 1e-9


def test_rank_one_factor_on_sparse_and_degenerate_matrices() -> None:
    M = np.zeros((5, 4))
    M[1, 2], M[3, 2], M[1, 0], M[3, 0] = 2.0, -6.0, 1.0, -3.0
    b, c = rank_one_factor(M)
    np.testing.assert_allclose(np.outer(b, c), M, atol=1e-15)
    assert b.shape == (5,) and c.shape == (4,)
    assert np.all(b[[0, 2, 4]] == 0) and np.all(c[[1, 3]] == 0)
    assert rank_one_factor(np.zeros((3, 3))) is None
    two = np.diag([1.0, 1e-6, 0.0])
    assert rank_one_factor(two) is None
    almost = np.outer([1.0, 2.0], [3.0, 1.0]) + np.array([[0.0, 1e-14], [0.0, 0.0]])
    assert rank_one_factor(almost) is not None  # rank one to the rounding level


def test_transmission_zeros_drop_the_infinite_ones() -> None:
    # (s + 2) / ((s + 1)(s + 3)(s + 5)): one finite zero, two at infinity
    A, B, C, D = scipy.signal.tf2ss([1.0, 2.0], np.poly([-1.0, -3.0, -5.0]))
    z = transmission_zeros(A, B[:, 0], C[0], 0.0)
    np.testing.assert_allclose(z, [-2.0], rtol=1e-12)
    # a biproper channel: as many finite zeros as poles
    A, B, C, D = scipy.signal.tf2ss(np.poly([-2.0, -7.0]) * 3.0, np.poly([-1.0, -4.0]))
    z = transmission_zeros(A, B[:, 0], C[0], float(D[0, 0]))
    np.testing.assert_allclose(np.sort(z.real), [-7.0, -2.0], rtol=1e-10)
    # a channel with a scaled-up b and c has the same zeros
    A, B, C, _ = scipy.signal.tf2ss([1.0, 2.0], np.poly([-1.0, -3.0, -5.0]))
    np.testing.assert_allclose(transmission_zeros(A, 1e8 * B[:, 0], 1e-5 * C[0]), [-2.0], rtol=1e-10)


def labelled() -> RootLocus:
    return model_root_locus(two_mode_sys(), "u", "y", 0.0, 4.0, 5, check_gains=None, radius_rad_s=20.01)


def test_labels_name_the_branch_and_its_conjugate() -> None:
    L = labelled()
    row = L.poles[2]
    upper = row[np.argmax(row.imag)]
    out = label_branches(L, 2.0, {"tool": upper})
    j = int(np.argmax(row.imag))
    jc = int(np.argmin(np.abs(row - np.conj(upper))))
    assert out.labels[j] == "tool" and out.labels[jc] == "tool_conjugate"
    assert sum(lab is not None for lab in out.labels) == 2
    np.testing.assert_array_equal(out.branch("tool"), L.poles[:, j])
    with pytest.raises(InvalidParameterError, match="^no branch is labelled 'pitching'$") as exc:
        out.branch("pitching")
    assert exc.value.field == "label"
    with pytest.raises(InvalidParameterError, match="^the labelling gain is not on the locus$") as exc:
        label_branches(L, 2.5, {"tool": upper})
    assert exc.value.field == "kd_base"
    with pytest.raises(NotConvergedError, match="^no branch passes through the tool pole") as exc:
        label_branches(L, 2.0, {"tool": upper + 1e-3})
    assert exc.value.field == "model"
    assert label_branches(L, 2.0 + 1e-13, {"tool": upper}).labels[j] == "tool"


def test_label_of_a_real_pole_has_no_conjugate() -> None:
    A, B, C, _ = scipy.signal.tf2ss([1.0], np.poly([-1.0, -5.0]))
    sys = StateSpace.from_arrays(A, B, C, inputs=["u"], outputs=["y"])
    L = model_root_locus(sys, "u", "y", 0.0, 1.0, 3, check_gains=None)
    out = label_branches(L, 0.0, {"slow": -1.0})
    assert sorted(str(lab) for lab in out.labels) == ["None", "slow"]


def test_visible_branches_and_json() -> None:
    L = labelled()
    assert L.visible_branches() == [int(j) for j in np.flatnonzero(np.any(np.abs(L.poles) <= 20.01, axis=0))]
    assert len(L.visible_branches()) == 2  # the 30 rad/s pair stays outside 20 rad/s
    far = int(np.argmax(np.abs(L.poles[0])))
    lab = label_branches(L, 0.0, {"fast": L.poles[0][far]})
    assert far in lab.visible_branches() and len(lab.visible_branches()) == 4
    d = L.to_dict()
    assert set(d) == {"gains", "gain_name", "branches", "open_loop_poles", "zeros", "n_branches_total",
                      "radius_rad_s", "direct_check_max_rel_error", "direct_check_gains",
                      "direct_check_tolerance_ratio", "inserted_gains", "fallback_gains"}
    assert d["gains"] == L.gains.tolist() and d["n_branches_total"] == 4 and d["radius_rad_s"] == 20.01
    assert len(d["branches"]) == 2
    j = L.visible_branches()[0]
    assert d["branches"][0] == {"real": L.poles[:, j].real.tolist(), "imag": L.poles[:, j].imag.tolist(),
                                "label": None, "mode": None}
    assert [complex(p["real"], p["imag"]) for p in d["open_loop_poles"]] == \
        [p for p in L.open_loop_poles if abs(p) <= 20.01]
    assert len(d["open_loop_poles"]) == 2
    assert [complex(p["real"], p["imag"]) for p in d["zeros"]] == list(L.zeros)  # |zero| = 20.006 < 20.01
    assert len(d["zeros"]) == 2
    tight = RootLocus(L.gains, L.poles, L.open_loop_poles, L.zeros, L.labels, "k", 0.0, 0, 0, 0, radius_rad_s=20.0)
    assert tight.to_dict()["zeros"] == []
    assert (d["direct_check_max_rel_error"], d["direct_check_gains"], d["direct_check_tolerance_ratio"],
            d["inserted_gains"], d["fallback_gains"]) == (L.direct_check_max_rel_error, L.direct_check_gains,
                                                          L.direct_check_tolerance_ratio, L.inserted_gains,
                                                          L.fallback_gains)
    named = RootLocus(L.gains, L.poles, L.open_loop_poles, L.zeros, L.labels, "k", 0.0, 0, 0, 0,
                      mode_names=("a", "a", "b", "b"))
    assert [br["mode"] for br in named.to_dict()["branches"]] == ["a", "a", "b", "b"]
    assert named.to_dict()["radius_rad_s"] is None and len(named.to_dict()["open_loop_poles"]) == 4


def test_radius_is_inclusive() -> None:
    """A branch or pole exactly at the radius is not beyond it (|-5| = 5 exactly)."""
    poles = np.array([[-5.0 + 0j, -9.0 + 0j], [-5.0 + 0j, -8.0 + 0j]])
    L = RootLocus(np.array([0.0, 1.0]), poles, np.array([-5.0 + 0j, -9.0 + 0j]), np.array([-5.0 + 0j]),
                  (None, None), "k", 0.0, 0, 0, 0, radius_rad_s=5.0)
    assert L.visible_branches() == [0]
    d = L.to_dict()
    assert d["open_loop_poles"] == [{"real": -5.0, "imag": 0.0}] and d["zeros"] == [{"real": -5.0, "imag": 0.0}]


def test_affine_locus_fields() -> None:
    A0 = np.array([[0.0, 1.0], [-3.0, -4.0]])
    A1 = np.outer([0.0, 1.0], [-1.0, 0.0])
    L = affine_root_locus(A0, A1, np.linspace(0.0, 0.5, 40), radius_rad_s=9.0)
    assert L.direct_check_gains == 25  # the default sample
    assert L.labels == (None, None) and L.radius_rad_s == 9.0 and L.fallback_gains == 0
    assert isinstance(L.direct_check_max_rel_error, float) and L.direct_check_max_rel_error <= 1e-9
    assert isinstance(L.direct_check_tolerance_ratio, float) and 0.0 <= L.direct_check_tolerance_ratio <= 1.0
    # well separated poles: the tolerance is DIRECT_CHECK_RTOL, so the ratio is the error over 1e-9
    assert L.direct_check_max_rel_error > 0.0
    assert L.direct_check_tolerance_ratio == pytest.approx(L.direct_check_max_rel_error / 1e-9, rel=1e-12)
    assert L.inserted_gains == 0


def test_dense_locus_fields_and_first_gain() -> None:
    A0 = np.diag([-1.0, -2.0, -3.0])
    A1 = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, -0.5]])
    gains = np.linspace(1.0, 3.0, 5)  # not starting at 0: the first row is A0 + K_0 A1
    L = affine_root_locus(A0, A1, gains, gain_name="kd")
    assert same_set_error(L.poles[0], np.linalg.eigvals(A0 + 1.0 * A1)) < 1e-12
    assert L.gain_name == "kd" and L.labels == (None,) * 3
    assert L.direct_check_max_rel_error == 0.0 and L.direct_check_tolerance_ratio == 0.0
    assert L.to_dict()["branches"][0]["label"] is None


def test_labelling_gain_tolerance_is_relative_above_one() -> None:
    A, B, C, _ = scipy.signal.tf2ss([1.0], np.poly([-1.0, -5.0]))
    sys = StateSpace.from_arrays(A, B, C, inputs=["u"], outputs=["y"])
    L = model_root_locus(sys, "u", "y", 0.0, 1000.0, 3, check_gains=None)
    row = L.poles[-1]
    # 1e-12 of the gain above 1, 1e-12 absolute below
    assert label_branches(L, 1000.0 + 5e-10, {"p": row[0]}).labels.count("p") == 1
    with pytest.raises(InvalidParameterError):
        label_branches(L, 1.5e-12, {"p": L.poles[0][0]})
    assert label_branches(L, 0.5e-12, {"p": L.poles[0][0]}).labels.count("p") == 1


def test_labelled_pole_tolerance_is_relative_above_one() -> None:
    A, B, C, _ = scipy.signal.tf2ss([1.0], np.poly([-1.0, -5.0]))
    sys = StateSpace.from_arrays(A, B, C, inputs=["u"], outputs=["y"])
    L = model_root_locus(sys, "u", "y", 0.0, 1.0, 3, check_gains=None)
    # 1e-6 of |p| for |p| > 1: -5 + 4e-6 is on the branch through -5
    assert label_branches(L, 0.0, {"fast": -5.0 + 4e-6}).labels.count("fast") == 1
    # 1e-6 absolute for |p| <= 1: -1 + 1.5e-6 is not on the branch through -1
    with pytest.raises(NotConvergedError):
        label_branches(L, 0.0, {"slow": -1.0 + 1.5e-6})


def test_rank_one_factor_of_large_entries() -> None:
    """A rig's A1 has entries of order 1e8 (K_D through the actuator): still rank one, to the
    rounding level relative to its size."""
    rng = np.random.default_rng(5)
    M = np.outer(rng.normal(size=6) * 1e5, rng.normal(size=6) * 1e4)
    fac = rank_one_factor(M)
    assert fac is not None
    np.testing.assert_allclose(np.outer(*fac), M, rtol=0, atol=1e-13 * np.abs(M).max())


def test_tiny_gain_ranges() -> None:
    """The narrowness test is relative (1e-12 of the larger bound) down to gains of 1e-150."""
    L = model_root_locus(two_mode_sys(), "u", "y", 0.0, 1e-13, 3, check_gains=1)
    np.testing.assert_allclose(L.poles[-1], L.poles[0], rtol=1e-12)  # a tiny gain moves nothing
    with pytest.raises(InvalidParameterError, match="too narrow") as exc:
        model_root_locus(two_mode_sys(), "u", "y", 0.0, 1e-200, 3)
    assert exc.value.field == "gain_max"


def brute_force_perm(d2: np.ndarray) -> np.ndarray:
    """The assignment of roots to branches with the smallest total distance, over all perms."""
    import itertools

    n = d2.shape[0]
    best = min(itertools.permutations(range(n)), key=lambda p: sum(np.sqrt(d2[p[j], j]) for j in range(n)))
    return np.array(best)


@pytest.mark.parametrize("case", range(4))
def test_match_perm_is_the_optimal_assignment_of_the_ambiguous_branches(case: int) -> None:
    from app.engine.stability.rootlocus import _match_perm

    rng = np.random.default_rng(case)
    pred = rng.normal(size=5) + 1j * rng.normal(size=5)
    roots = pred.copy()
    # two or three roots land next to another branch's prediction (rows: roots, cols: predictions)
    if case % 2:
        roots[[1, 3]] = pred[[3, 1]] + 0.01
    else:
        roots[[0, 2, 4]] = pred[[2, 4, 0]] + 0.01j
    roots += 1e-3 * rng.normal(size=5)
    d2 = np.abs(roots[:, None] - pred[None, :]) ** 2
    perm = _match_perm(d2)
    np.testing.assert_array_equal(perm, brute_force_perm(d2))
    np.testing.assert_allclose(roots[perm], pred, atol=0.05)


def test_gain_grid_size_bounds() -> None:
    np.testing.assert_array_equal(_gain_grid(0.0, 1.0, 2), [0.0, 1.0])
    assert _gain_grid(0.0, 1.0, MAX_GAINS // 2).size == MAX_GAINS // 2


@pytest.mark.parametrize("kappa", [0.0, 0.7, -2.5])
def test_tangent_is_the_derivative_of_the_closed_loop_poles(kappa: float) -> None:
    """ds/dkappa against central differences of eig(A0 + kappa b c^T)."""
    sys = two_mode_sys()
    b, c = sys.B[:, 0], sys.C[0]
    loop = RankOneLoop.build(sys.A, b, c)
    tr = _Tracker(loop, lambda k: k, None)
    s = np.linalg.eigvals(sys.A + kappa * np.outer(b, c)).astype(complex)
    t = tr.tangent(s, kappa)
    h = 1e-6
    up = np.linalg.eigvals(sys.A + (kappa + h) * np.outer(b, c))
    dn = np.linalg.eigvals(sys.A + (kappa - h) * np.outer(b, c))
    for j, sj in enumerate(s):
        fd = (up[np.argmin(np.abs(up - sj))] - dn[np.argmin(np.abs(dn - sj))]) / (2 * h)
        assert abs(t[j] - fd) <= 1e-5 * max(abs(fd), 1.0), (j, t[j], fd)


def test_simple_loci_need_no_fallback() -> None:
    for d in (0.0, 0.02):
        L = model_root_locus(two_mode_sys(d), "u", "y", 0.0, 40.0, 40, check_gains=5)
        assert L.fallback_gains == 0
        # no pole within 1e-3 of another: the tolerance is DIRECT_CHECK_RTOL throughout
        assert L.direct_check_max_rel_error > 0.0
        assert L.direct_check_tolerance_ratio == pytest.approx(L.direct_check_max_rel_error / 1e-9, rel=1e-12)


def test_a_range_through_zero_gain_passes_the_open_loop_poles() -> None:
    sys = two_mode_sys()
    L = model_root_locus(sys, "u", "y", -2.0, 2.0, 5, check_gains=None)
    i = int(np.flatnonzero(L.gains == 0.0)[0])
    assert same_set_error(L.poles[i], np.linalg.eigvals(sys.A)) < 1e-12
    assert L.fallback_gains == 0
    for k, row in zip(L.gains, L.poles, strict=True):
        assert same_set_error(row, closed_loop(sys.A, sys.B[:, 0], sys.C[0], 0.0, k)) < 1e-9


# ------------------------------------------------------------------ _sweep's refinement, on known branches


class LineTracker:
    """A stand-in for ``_Tracker`` with known branches s_j(K) = a_j + b_j K (kappa = K).

    Its continuation step is exact (s + (K1 - K0) b) but reports failure for a step wider than
    ``max_step`` or ending on a gain in ``bad`` (then it returns NaN poles, which must not be
    used); ``direct`` gives the exact poles in reversed order, as a dense eig may. So the gains
    ``_sweep`` returns follow from its documented construction alone: a failed step is halved,
    a step's depth is log2 of the interval's width over its own, and at depth ``max_depth`` (or
    at the gain limit) the poles come from the direct solve, assigned to the branches by their
    Euler predictions.
    """

    def __init__(self, a, b, max_step: float = np.inf, bad: tuple[float, ...] = ()) -> None:  # noqa: ANN001
        from types import SimpleNamespace

        self.a = np.asarray(a, dtype=complex)
        self.b = np.asarray(b, dtype=complex)
        self.max_step, self.bad = max_step, bad
        self.loop = SimpleNamespace(all_open_loop=lambda: self.a.copy(), fixed=np.zeros(0, dtype=complex))
        self.fallbacks = 0

    def kappa_of(self, k: float) -> float:
        return float(k)

    def exact(self, k: float) -> np.ndarray:
        return self.a + self.b * k

    def tangent(self, s: np.ndarray, kappa: float) -> np.ndarray:
        return self.b.copy()

    def step(self, s, t, k0: float, k1: float):  # noqa: ANN001, ANN201
        ok = k1 - k0 <= self.max_step and k1 not in self.bad
        return (s + (k1 - k0) * t if ok else np.full_like(s, np.nan)), t.copy(), ok

    def direct(self, gain: float) -> np.ndarray:
        return self.exact(gain)[::-1].copy()


def sweep_of(tr: LineTracker, gains, **kw):  # noqa: ANN001, ANN003, ANN201
    from app.engine.stability.rootlocus import _sweep

    g, poles, inserted = _sweep(tr, np.asarray(gains, dtype=float), **kw)
    for k, row in zip(g, poles, strict=True):
        np.testing.assert_allclose(row, tr.exact(k), rtol=0, atol=1e-12)
    return g, inserted


A_LINE, B_LINE = [0.5 + 1j, -2.0], [1.0 - 0.5j, 0.25]


def test_sweep_halves_a_step_until_continuation_accepts_it() -> None:
    tr = LineTracker(A_LINE, B_LINE, max_step=1.0 / 8.0)
    g, inserted = sweep_of(tr, [0.0, 1.0])
    np.testing.assert_array_equal(g, np.arange(9) / 8.0)
    assert inserted == 7 and tr.fallbacks == 0
    # the default depth limit is 7 halvings: a step of 2**-7 of the interval is still tried
    tr = LineTracker(A_LINE, B_LINE, max_step=1.0 / 128.0)
    g, inserted = sweep_of(tr, [0.0, 1.0])
    np.testing.assert_array_equal(g, np.arange(129) / 128.0)
    assert inserted == 127 and tr.fallbacks == 0
    tr = LineTracker(A_LINE, B_LINE, max_step=1.0 / 128.0)
    g, inserted = sweep_of(tr, [0.0, 1.0], max_depth=6)  # 2**-6 fails, taken from the direct solve
    np.testing.assert_array_equal(g, np.arange(65) / 64.0)
    assert inserted == 63 and tr.fallbacks == 64


@pytest.mark.parametrize("gains", [[0.0, 1.0], [0.0, 0.5, 1.0], [-1.0, 0.0, 1.0], [0.25, 1.0, 3.0]])
def test_sweep_a_gain_failing_from_every_start_is_approached_to_the_depth_limit(gains: list[float]) -> None:
    """The step to K = 1 fails from every gain: halvings from the interval's start towards it,
    w / 2, w / 4, ... up to w / 2**7 short of it (the depth of a step is its width's, also when
    retried from an accepted midpoint), then the dense solve at K = 1."""
    tr = LineTracker(A_LINE, B_LINE, bad=(1.0,))
    g, inserted = sweep_of(tr, gains)
    i = gains.index(1.0)
    lo, w = gains[i - 1], 1.0 - gains[i - 1]
    approach = 1.0 - w * 2.0 ** -np.arange(1, 8)
    expected = np.concatenate([gains[:i], approach, gains[i:]])
    np.testing.assert_allclose(g, expected, rtol=0, atol=1e-15)
    assert g[i] == 0.5 * (lo + 1.0)
    assert inserted == 7 and tr.fallbacks == 1
    # without refinement the failed step is the dense solve at once
    tr = LineTracker(A_LINE, B_LINE, bad=(1.0,))
    g, inserted = sweep_of(tr, gains, max_depth=0)
    np.testing.assert_array_equal(g, gains)
    assert inserted == 0 and tr.fallbacks == 1


def test_sweep_refines_each_interval_on_its_own() -> None:
    tr = LineTracker(A_LINE, B_LINE, bad=(1.0, 4.0))
    g, inserted = sweep_of(tr, [0.0, 1.0, 4.0])
    expected = np.concatenate([[0.0], 1.0 - 2.0 ** -np.arange(1, 8), [1.0],
                               4.0 - 3.0 * 2.0 ** -np.arange(1, 8), [4.0]])
    np.testing.assert_allclose(g, expected, rtol=0, atol=1e-15)
    assert inserted == 14 and tr.fallbacks == 2


def test_sweep_inserts_at_most_max_inserted_gains() -> None:
    """gains.size + max_inserted gains at most: past the limit a failed step is the direct solve."""
    tr = LineTracker(A_LINE, B_LINE, max_step=1.0 / 8.0)
    g, inserted = sweep_of(tr, [0.0, 1.0], max_inserted=2)
    np.testing.assert_array_equal(g, [0.0, 0.25, 0.5, 1.0])
    assert inserted == 2 and tr.fallbacks == 3
    tr = LineTracker(A_LINE, B_LINE, max_step=1.0 / 8.0)
    g, inserted = sweep_of(tr, [0.0, 1.0], max_inserted=0)
    np.testing.assert_array_equal(g, [0.0, 1.0])
    assert inserted == 0 and tr.fallbacks == 1
    # the sweep from K = 0 to a first gain away from zero has the same limit
    tr = LineTracker(A_LINE, B_LINE, max_step=0.25)
    g, inserted = sweep_of(tr, [1.0, 2.0], max_inserted=0)
    np.testing.assert_array_equal(g, [1.0, 2.0])
    assert inserted == 0 and tr.fallbacks == 2


def test_sweep_at_adjacent_floats_takes_the_direct_solve() -> None:
    """No midpoint between two neighbouring floating-point gains: the failed step is not halved."""
    k1 = float(np.nextafter(1.0, 2.0))
    tr = LineTracker(A_LINE, B_LINE, bad=(k1,))
    g, inserted = sweep_of(tr, [0.0, 1.0, k1])
    np.testing.assert_array_equal(g, [0.0, 1.0, k1])
    assert inserted == 0 and tr.fallbacks == 1


@pytest.mark.parametrize("g0", [1.0, 2.5, -1.5])
def test_sweep_starting_away_from_zero_continues_from_the_open_loop_poles(g0: float) -> None:
    """The first gain's poles come from a sweep from K = 0 (refined too: steps of at most 1/4),
    whose gains are not returned; only the requested range's insertions are counted."""
    tr = LineTracker(A_LINE, B_LINE, max_step=0.25)
    g, inserted = sweep_of(tr, [g0, g0 + 1.0])
    np.testing.assert_allclose(g, g0 + np.arange(5) / 4.0, rtol=0, atol=1e-15)
    assert inserted == 3 and tr.fallbacks == 0


@pytest.mark.parametrize(("a", "b"), [([5 + 1j, -3 - 3j], [-4 - 3j, 1j]), ([-6 + 3j, 4 - 1j], [1.0, -3 + 1j])])
def test_sweep_fallback_assigns_the_direct_poles_by_the_euler_prediction(a, b) -> None:  # noqa: ANN001
    """At K = 2 (from 1) each branch gets the root nearest s + (K1 - K0) ds/dK; the branches are
    chosen so that the roots nearest the poles at K = 1 (or a prediction with another step) are
    the other branch's."""
    tr = LineTracker(a, b, bad=(2.0,))
    g, _ = sweep_of(tr, [0.0, 1.0, 2.0], max_depth=0)
    np.testing.assert_array_equal(g, [0.0, 1.0, 2.0])
    assert tr.fallbacks == 1


# ------------------------------------------------------------------ _direct_check on known eigenvalues


def direct_check_of(diag, gains, poles, count):  # noqa: ANN001, ANN201
    """_direct_check for A(K) = diag + K e1 e1^T, whose eigenvalues are the diagonal with the
    first entry moved by K (exact in floating point)."""
    from app.engine.stability.rootlocus import _direct_check

    e1 = np.zeros(len(diag))
    e1[0] = 1.0
    tr = _Tracker(RankOneLoop.build(np.diag(np.asarray(diag, dtype=float)), e1, e1.copy()), lambda k: float(k), None)
    return _direct_check(tr, np.asarray(gains, dtype=float), np.asarray(poles, dtype=complex), count)


def test_direct_check_error_is_relative_to_the_pole_above_one() -> None:
    # |dp| / max(|p|, 1): 3e-10 at -0.5 (absolute below 1), 2e-9 at -10 (2e-10 relative)
    worst, ratio, n = direct_check_of([-0.5, -10.0], [0.0], [[-0.5 + 3e-10, -10.0 + 2e-9]], None)
    assert worst == pytest.approx(3e-10, rel=1e-5) and ratio == pytest.approx(0.3, rel=1e-5) and n == 1
    worst, ratio, _ = direct_check_of([-0.5, -10.0], [0.0], [[-0.5, -10.0 + 6e-9]], None)
    assert worst == pytest.approx(6e-10, rel=1e-5) and ratio == pytest.approx(0.6, rel=1e-5)


def test_direct_check_loosens_the_tolerance_for_poles_within_1e3_of_another() -> None:
    # -10 and -10.005: 5e-3 apart, within 1e-3 |p| = 1e-2: tolerance CLUSTER_RTOL = 1e-7
    worst, ratio, _ = direct_check_of([-10.0, -10.005, -1.0], [0.0], [[-10.0 + 5e-7, -10.005, -1.0]], None)
    assert worst == pytest.approx(5e-8, rel=1e-5) and ratio == pytest.approx(0.5, rel=1e-5)
    # -1 and -3 are 2 apart: the tolerance stays 1e-9 for both
    worst, ratio, _ = direct_check_of([-1.0, -3.0], [0.0], [[-1.0, -3.0 + 1.5e-9]], None)
    assert worst == pytest.approx(5e-10, rel=1e-5) and ratio == pytest.approx(0.5, rel=1e-5)


def test_direct_check_samples_count_spread_gains_including_both_ends() -> None:
    gains = np.arange(10.0)
    poles = np.array([[-1.0 + k, -3.0] for k in gains], dtype=complex)
    poles[3, 1] += 3e-10   # checked with 4 gains (rows 0, 3, 6, 9): 1e-10 relative
    poles[9, 1] += 6e-10   # the last gain: 2e-10
    poles[4, 1] += 3e-3    # not among the 4
    worst, ratio, n = direct_check_of([-1.0, -3.0], gains, poles, 4)
    assert n == 4 and worst == pytest.approx(2e-10, rel=1e-5) and ratio == pytest.approx(0.2, rel=1e-5)
    worst, _, n = direct_check_of([-1.0, -3.0], gains, poles, 2)  # the two ends
    assert n == 2 and worst == pytest.approx(2e-10, rel=1e-5)
    for count in (None, 10, 25):  # every gain
        worst, ratio, n = direct_check_of([-1.0, -3.0], gains, poles, count)
        assert n == 10 and worst == pytest.approx(1e-3, rel=1e-5) and ratio == pytest.approx(1e6, rel=1e-5)


# ------------------------------------------------------------------ transmission_zeros


def test_transmission_zeros_of_a_badly_scaled_realisation() -> None:
    """(s + 2) / ((s + 1)(s + 3)(s + 5)) in the coordinates T x, T = diag(1, 1e4, 1e-4): the
    balancing must be a similarity of the whole channel (A, b, c)."""
    A, B, C, _ = scipy.signal.tf2ss([1.0, 2.0], np.poly([-1.0, -3.0, -5.0]))
    T = np.diag([1.0, 1e4, 1e-4])
    Ti = np.diag(1.0 / np.diag(T))
    np.testing.assert_allclose(transmission_zeros(T @ A @ Ti, T @ B[:, 0], C[0] @ Ti), [-2.0], rtol=1e-10)
    # with a feedthrough: 3 (s + 2)(s + 7) / ((s + 1)(s + 4)), b and c of very different sizes
    A, B, C, D = scipy.signal.tf2ss(np.poly([-2.0, -7.0]) * 3.0, np.poly([-1.0, -4.0]))
    T = np.diag([1e3, 1e-2])
    Ti = np.diag(1.0 / np.diag(T))
    z = transmission_zeros(T @ A @ Ti, 1e5 * T @ B[:, 0], 1e-3 * C[0] @ Ti, 1e2 * float(D[0, 0]))
    np.testing.assert_allclose(np.sort(z.real), [-7.0, -2.0], rtol=1e-10)
    assert z.size == 2


@pytest.mark.parametrize("scale", [1.0, 0.01])
def test_transmission_zeros_beyond_1e6_times_the_norm_of_a_count_as_infinite(scale: float) -> None:
    """A = diag(-1, -2) scale (||A|| = 2 scale); c1 / (s + scale) + c2 / (s + 2 scale) with
    c1 + c2 = 1 has its one zero at -(2 c1 + c2) scale: kept at 0.5e6 ||A||, dropped at 2e6 ||A||
    (also for ||A|| < 1: the norm is not floored at 1); ||A|| is the 1-norm of the balanced A."""
    A = np.diag([-1.0, -2.0]) * scale
    for factor, kept in ((0.5e6, True), (1.05e6, False), (2e6, False)):  # ||A||_1 (the Frobenius norm is 2.24 scale)
        Z = factor * 2.0 * scale
        c1 = (Z - scale) / scale
        z = transmission_zeros(A, [1.0, 1.0], [c1, 1.0 - c1])
        if kept:
            np.testing.assert_allclose(z, [-Z], rtol=1e-8)
        else:
            assert z.size == 0


def test_transmission_zero_at_the_origin_and_column_shaped_b_and_c() -> None:
    """A velocity output: s / (m s^2 + c s + k) has its zero at s = 0 exactly (alpha = 0 there);
    b and c may be given as a column and a row, as in B and C."""
    m, cd, k = 2.0, 0.6, 50.0
    A = np.array([[0.0, 1.0], [-k / m, -cd / m]])
    B = np.array([[0.0], [1.0 / m]])
    C = np.array([[0.0, 1.0]])  # velocity
    z = transmission_zeros(A, B, C)
    assert z.size == 1 and abs(z[0]) < 1e-12
    np.testing.assert_allclose(transmission_zeros(A, B, np.array([[1.0, 0.0]])), np.zeros(0))


def test_direct_check_tolerance_follows_the_eigenvalue_condition_number() -> None:
    """A = V diag(-1, -2) V^-1 with V = [[1, 1], [1, 1 + 3e-4]]: entries of order 3e3 of opposite
    signs (no diagonal scaling makes it normal), eigenvalue condition numbers of order 1e4. A
    3e-8 relative error is then within ten times the reference eig's first-order bound
    eps ||A||_2 kappa_i / |p_i| (computed here from its left and right eigenvectors), though 30
    times DIRECT_CHECK_RTOL."""
    from app.engine.stability.rootlocus import _direct_check

    V = np.array([[1.0, 1.0], [1.0, 1.0 + 3e-4]])
    lam = np.array([-1.0, -2.0])
    A = V @ np.diag(lam) @ np.linalg.inv(V)
    loop = RankOneLoop.build(A, np.zeros(2), np.zeros(2))
    tr = _Tracker(loop, lambda k: float(k), None)
    got = lam * (1.0 + 3e-8)
    worst, ratio, _ = _direct_check(tr, np.array([0.0]), got[None, :], None)
    w, vl, vr = scipy.linalg.eig(loop.A0, left=True, right=True)
    kap = np.linalg.norm(vl, axis=0) * np.linalg.norm(vr, axis=0) / np.abs(np.sum(vl.conj() * vr, axis=0))
    kap = kap[[int(np.argmin(np.abs(w - p))) for p in lam]]
    tol = np.maximum(1e-9, 10.0 * np.finfo(float).eps * np.linalg.norm(loop.A0, 2) * kap / np.abs(lam))
    assert np.all(tol > 3e-8)
    rel = np.abs(lam) * 3e-8 / np.maximum(np.abs(lam), 1.0)
    assert worst == pytest.approx(3e-8, rel=1e-2)
    assert ratio == pytest.approx(np.max(rel / tol), rel=1e-2) and ratio < 1.0


def test_gain_too_large_with_unequal_b_and_c_sizes() -> None:
    """||A|| + |kappa| max|b| max|c| for b scaled by 4 and c by 1/4 (the same channel): the
    product, not the quotient, of the sizes of b and c."""
    base = two_mode_sys()
    sys = StateSpace.from_arrays(base.A, 4.0 * base.B, base.C / 4.0, inputs=["u"], outputs=["y"])
    size = np.abs(sys.A).max() + 1e200 * (4.0 * np.abs(base.B).max()) * (np.abs(base.C).max() / 4.0)
    text = f"{size:.3g}".replace("+", r"\+")
    with pytest.raises(InvalidParameterError, match=f"entries of order {text}: the gain is too large"):
        model_root_locus(sys, "u", "y", 0.0, 1e200, 5)


def test_refinement_keeps_each_step_within_a_tenth_of_the_pole_size() -> None:
    """G = 1 / (s + 1): the pole is -1 - k, from -1 to -11 over one requested step. The step is
    halved until no pole moves by more than 10 % of max(|s|, 1) (the documented "poles moving
    fast" test), so log(11) / log(1 / 0.9) = 23 steps at least (the smallest, 10 / 2**7, is
    within the 10 % at |s| = 1)."""
    sys = StateSpace.from_arrays([[-1.0]], [[1.0]], [[1.0]], inputs=["u"], outputs=["y"])
    L = model_root_locus(sys, "u", "y", 0.0, 10.0, 2, check_gains=None)
    np.testing.assert_allclose(L.poles[:, 0], -1.0 - L.gains, rtol=1e-12)
    assert L.fallback_gains == 0 and L.inserted_gains == L.gains.size - 2 >= 23
    s = L.poles[:, 0]
    moved = np.abs(np.diff(s))
    assert np.all(moved <= 0.1 * np.maximum(np.maximum(np.abs(s[1:]), np.abs(s[:-1])), 1.0))



@pytest.mark.parametrize(("v21", "delta", "third"), [(3.0, 1e-3, -5000.0), (3.0, 3e-4, -1.5)])
def test_direct_check_bound_per_eigenvalue_of_a_block_diagonal_a(v21: float, delta: float, third: float) -> None:
    """A = blockdiag(V diag(-1, -2) V^-1, third) with V = [[1, 1], [v21, v21 + delta]]: the pair
    is ill-conditioned (kappa of order 1 / delta), the third eigenvalue has kappa = 1; the
    eigenvector matrices have unequal row norms and ||A||_F differs from ||A||_2 (third =
    -5000). A 3e-8 relative error on the pair only: the ratio is the largest error over
    ten times eps ||A||_2 kappa_i / |p_i| (from the left and right eigenvectors, paired with
    the nearest eigenvalue), computed here."""
    from app.engine.stability.rootlocus import _direct_check

    V = np.array([[1.0, 1.0], [v21, v21 + delta]])
    A = np.zeros((3, 3))
    A[:2, :2] = V @ np.diag([-1.0, -2.0]) @ np.linalg.inv(V)
    A[2, 2] = third
    lam = np.array([-1.0, -2.0, third])
    loop = RankOneLoop.build(A, np.zeros(3), np.zeros(3))
    tr = _Tracker(loop, lambda k: float(k), None)
    got = lam * (1.0 + np.array([3e-8, 3e-8, 0.0]))
    worst, ratio, _ = _direct_check(tr, np.array([0.0]), got[None, :], None)
    w, vl, vr = scipy.linalg.eig(loop.A0, left=True, right=True)
    kap = np.linalg.norm(vl, axis=0) * np.linalg.norm(vr, axis=0) / np.abs(np.sum(vl.conj() * vr, axis=0))
    kap = kap[[int(np.argmin(np.abs(w - p))) for p in lam]]
    # the error against the reference eig itself (its own error is of order eps kappa ||A||)
    ref = np.linalg.eigvals(loop.A0)
    ref = ref[[int(np.argmin(np.abs(ref - p))) for p in lam]]
    mag = np.maximum(np.abs(ref), 1.0)
    tol = np.maximum(1e-9, 10.0 * np.finfo(float).eps * np.linalg.norm(loop.A0, 2) * kap / mag)
    rel = np.abs(got - ref) / mag
    assert worst == pytest.approx(np.max(rel), rel=1e-9) and worst == pytest.approx(3e-8, rel=0.2)
    assert ratio == pytest.approx(np.max(rel / tol), rel=1e-2) and ratio < 1.0
