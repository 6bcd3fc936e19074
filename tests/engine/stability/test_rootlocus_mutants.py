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
