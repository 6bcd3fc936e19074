"""Lobe-diagram behaviours found unpinned by mutation testing (issue 18, docs/testing.md).

Most tests here drive :func:`lobes_from_mu` with a synthetic ``mu(omega)`` whose phase
epsilon and inverse limiting depth 1 / depth (that is Re mu / depth_scale) are both linear in
omega. On such a branch the code's linear interpolation between grid points (of the phase and
of 1 / depth) is exact, so the boundary at a speed has a closed form:
the crossings of omega tau - epsilon(omega) = 2 pi k are
omega_k = (2 pi k + e0) / (tau - e1), and the boundary is the smallest depth among them.
Every expected number below comes from that formula or from the definitions
n_k = 60 omega / (N (2 pi k + epsilon)), epsilon = (pi + 2 arg mu) mod 2 pi.
"""

from __future__ import annotations

import numpy as np
import pytest

from app.engine.core.errors import InvalidParameterError, NonFiniteError, UnstableModelError
from app.engine.core.statespace import StateSpace
from app.engine.stability.bmax import check_stable
from app.engine.stability.lobes import (
    MAX_LOBES,
    _branches,
    lobes_from_mu,
    turning_grid,
    turning_lobes,
)

# the synthetic branch: omega in [100, 200] rad/s on 11 points (steps of 0.5 rad in epsilon)
W = np.linspace(100.0, 200.0, 11)
E1, E0 = 0.05, -4.5            # epsilon = E0 + E1 omega: 0.5 ... 5.5 rad
Q1, Q0 = -1.0 / 150.0, 5.0 / 3.0  # 1 / depth = Q0 + Q1 omega: depth 1 ... 3
DEPTH_SCALE = 0.5


def eps_of(w: np.ndarray) -> np.ndarray:
    return E0 + E1 * w


def depth_of(w: np.ndarray) -> np.ndarray:
    return 1.0 / (Q0 + Q1 * w)


def eps_code(mu: np.ndarray) -> np.ndarray:
    """epsilon = (pi + 2 arg mu) mod 2 pi, the phase as the code reads it."""
    return np.mod(np.pi + 2.0 * np.angle(mu), 2 * np.pi)


def synthetic_mu(w: np.ndarray) -> np.ndarray:
    """mu with Re mu = DEPTH_SCALE / depth and arg mu = (epsilon - pi) / 2."""
    re = DEPTH_SCALE / depth_of(w)
    return re * (1.0 + 1j * np.tan((eps_of(w) - np.pi) / 2.0))


def exact_boundary(speed_rpm: np.ndarray, teeth: int, depth=depth_of) -> np.ndarray:  # noqa: ANN001
    out = np.full(speed_rpm.size, np.inf)
    for i, n in enumerate(speed_rpm):
        tau = 60.0 / (teeth * n)
        h = (W[[0, -1]] * tau - eps_of(W[[0, -1]])) / (2 * np.pi)
        ks = np.arange(np.floor(h.min()) + 1, np.floor(h.max()) + 1)
        if ks.size:
            wk = (2 * np.pi * ks + E0) / (tau - E1)
            out[i] = depth(wk).min()
    return out


def expected_lobes(w: np.ndarray, lo: float, hi: float, teeth: int) -> list[tuple[int, np.ndarray]]:
    eps = eps_of(W)
    out = []
    for k in range(MAX_LOBES):
        n = 60.0 * w / (teeth * (2 * np.pi * k + eps))
        sel = (n >= lo) & (n <= hi)
        if np.any(sel):
            out.append((k, w[sel]))
    return out


def test_synthetic_branch_phase_and_depth_are_what_the_code_reads() -> None:
    mu = synthetic_mu(W)
    np.testing.assert_allclose(eps_code(mu), eps_of(W), rtol=1e-12)
    np.testing.assert_allclose(DEPTH_SCALE / mu.real, depth_of(W), rtol=1e-12)


@pytest.mark.parametrize("teeth", [1, 2])
def test_envelope_is_the_exact_crossing_depth_on_a_linear_branch(teeth: int) -> None:
    # steps of 0.5 rad in epsilon: an unwrap with a wrong period would alter the phase. Above
    # 90 / N rev/min (omega tau - epsilon) / 2 pi advances by less than 1 per grid step, so
    # each step holds at most one crossing (below it: the next test)
    speeds = (100.0 / teeth, 1100.0 / teeth)
    d = lobes_from_mu(W, synthetic_mu(W), DEPTH_SCALE, teeth=teeth, spindle_speed_rpm=speeds,
                      envelope_points=300)
    sp = np.asarray(d.envelope_speed_rpm)
    np.testing.assert_allclose(sp, np.logspace(np.log10(speeds[0]), np.log10(speeds[1]), 300), rtol=1e-12)
    expected = exact_boundary(sp, teeth)
    assert np.isfinite(expected).sum() > 150
    np.testing.assert_allclose(d.envelope_b_lim, expected, rtol=1e-9)
    assert d.asymptote == pytest.approx(1.0, rel=1e-12)


def depth_falling(w: np.ndarray) -> np.ndarray:
    """The synthetic depth mirrored along the branch: 3 at omega = 100 down to 1 at 200."""
    return 1.0 / (Q0 + Q1 * (300.0 - w))


@pytest.mark.parametrize("teeth", [1, 3])
@pytest.mark.parametrize("falling", [False, True])
def test_envelope_takes_every_lobe_crossed_within_one_grid_step(teeth: int, falling: bool) -> None:
    """Below 90 / N rev/min one grid step crosses several integers (up to 7 at 2 / N rev/min):
    the boundary is the smallest depth among all of them, the lowest-k one when the depth rises
    with omega, the highest-k one when it falls (one crossing per step read up to 20 % high)."""
    depth = depth_falling if falling else depth_of
    mu = DEPTH_SCALE / depth(W) * (1.0 + 1j * np.tan((eps_of(W) - np.pi) / 2.0))
    speeds = (2.0 / teeth, 90.0 / teeth)
    d = lobes_from_mu(W, mu, DEPTH_SCALE, teeth=teeth, spindle_speed_rpm=speeds, envelope_points=200)
    sp = np.asarray(d.envelope_speed_rpm)
    h = (W[:, None] * (60.0 / (teeth * sp))[None, :] - eps_of(W)[:, None]) / (2 * np.pi)
    assert np.max(np.diff(np.floor(h), axis=0)) >= 5  # several lobes within one step
    expected = exact_boundary(sp, teeth, depth)
    assert np.all(np.isfinite(expected))
    np.testing.assert_allclose(d.envelope_b_lim, expected, rtol=1e-9)


def test_lobes_hold_every_grid_point_in_range_and_no_other() -> None:
    lo, hi = 0.5, 400.0  # down to below 1 rev/min: slow speeds are speeds too
    w_slow = W / 100.0   # the same mu values at 1 ... 2 rad/s
    d = lobes_from_mu(w_slow, synthetic_mu(W), DEPTH_SCALE, spindle_speed_rpm=(lo, hi))
    exp = expected_lobes(w_slow, lo, hi, 1)
    assert [lobe.k for lobe in d.lobes] == [k for k, _ in exp]
    for lobe, (k, w) in zip(d.lobes, exp, strict=True):
        np.testing.assert_array_equal(lobe.chatter_frequency_rad_s, w)
        np.testing.assert_allclose(lobe.spindle_speed_rpm, 60.0 * w / (2 * np.pi * k + eps_of(w * 100.0)),
                                   rtol=1e-12)
        np.testing.assert_allclose(lobe.b_lim, depth_of(w * 100.0), rtol=1e-12)
    assert any(min(lobe.spindle_speed_rpm) < 1.0 for lobe in d.lobes)


def test_range_ends_are_inclusive() -> None:
    mu = synthetic_mu(W)
    eps = eps_code(mu)
    n3 = 60.0 * W / (1 * (2 * np.pi * 3 + eps))
    lo, hi = float(n3[2]), float(n3[4])  # speeds of two grid points of lobe 3 (n rises with omega)
    d = lobes_from_mu(W, mu, DEPTH_SCALE, spindle_speed_rpm=(lo, hi))
    lobe3 = next(lobe for lobe in d.lobes if lobe.k == 3)
    assert lobe3.chatter_frequency_rad_s == tuple(W[2:5])


def test_lobe_count_is_capped_at_max_lobes() -> None:
    d = lobes_from_mu(W, synthetic_mu(W), DEPTH_SCALE, spindle_speed_rpm=(1e-3, 1e5), envelope_points=2)
    assert [lobe.k for lobe in d.lobes] == list(range(MAX_LOBES))


@pytest.mark.parametrize("count", [1, 3, MAX_LOBES])
def test_requested_number_of_lobes(count: int) -> None:
    d = lobes_from_mu(W, synthetic_mu(W), DEPTH_SCALE, spindle_speed_rpm=(1e-3, 1e5), lobes=count,
                      envelope_points=2)
    assert [lobe.k for lobe in d.lobes] == list(range(count))


def test_default_speed_range_from_lobe_zero_and_lobe_nineteen() -> None:
    d = lobes_from_mu(W, synthetic_mu(W), DEPTH_SCALE)
    eps = eps_of(W)  # 0.5 ... 5.5, every depth within 20 x the asymptote (1 ... 3)
    top = np.max(60.0 * W / eps)                     # lobe 0 at its smallest phase (0.5 rad)
    bottom = np.min(60.0 * W / (2 * np.pi * 19 + eps))
    assert d.envelope_speed_rpm[0] == pytest.approx(bottom, rel=1e-12)
    assert d.envelope_speed_rpm[-1] == pytest.approx(1.2 * top, rel=1e-12)
    # the defaults: one tooth, 500 envelope points, no unit
    assert d.teeth == 1 and len(d.envelope_speed_rpm) == 500 and d.b_lim_unit == ""
    # with lobes=5 the range starts at the lowest speed of lobe 4
    d5 = lobes_from_mu(W, synthetic_mu(W), DEPTH_SCALE, lobes=5)
    assert d5.envelope_speed_rpm[0] == pytest.approx(np.min(60.0 * W / (2 * np.pi * 4 + eps)), rel=1e-12)


def test_unit_and_teeth_are_passed_through() -> None:
    d = lobes_from_mu(W, synthetic_mu(W), DEPTH_SCALE, teeth=3, spindle_speed_rpm=(10.0, 100.0), b_lim_unit="mm")
    assert d.b_lim_unit == "mm" and d.teeth == 3


def test_zero_phase_point_gives_no_division_warning() -> None:
    # arg mu = -pi/2 to the last bit: epsilon = 0 exactly, lobe 0 at infinite speed
    w = np.array([100.0, 110.0, 120.0])
    mu = np.array([1e-300 - 1j, 0.2 - 0.1j, 0.3 + 0.1j])
    assert eps_code(mu[0]) == 0.0
    d = lobes_from_mu(w, mu, DEPTH_SCALE, spindle_speed_rpm=(100.0, 5000.0))  # RuntimeWarning is an error
    assert all(np.all(np.isfinite(lobe.spindle_speed_rpm)) for lobe in d.lobes)
    assert d.asymptote == pytest.approx(DEPTH_SCALE / 0.3, rel=1e-12)


def runs_asymptote(re: np.ndarray) -> float:
    """DEPTH_SCALE / the largest Re mu: every positive sample is a chatter frequency, also an
    isolated one (its branch runs between the zero crossings of Re mu on either side)."""
    return DEPTH_SCALE / float(re[re > 0].max())


@pytest.mark.parametrize("re", [
    [0.9, 0.5, 0.4, -1.0, 0.2, 0.3, -1.0],     # a run from the first grid point
    [-1.0, 0.9, 0.5, -1.0, 0.2, 0.3, -1.0],    # a run from the second grid point
    [-1.0, 0.2, 0.3, -1.0, 0.4, 0.5, 0.9],     # a run to the last grid point
    [-1.0, 0.2, 0.3, 0.25, -1.0, 5.0, -1.0],   # an isolated positive sample is a branch too
    [-1.0, -2.0, 0.2, 0.6, -1.0, -1.0, -1.0],  # a run from an even index after a negative pair
    [0.2, 0.25, -1.0, 0.3, 0.0, 0.6, -1.0],    # Re mu exactly 0 ends a run (no branch through it)
])
def test_asymptote_from_runs_of_positive_real_part(re: list[float]) -> None:
    r = np.asarray(re)
    w = np.linspace(100.0, 160.0, r.size)
    mu = r * (1.0 + 0.2j)
    d = lobes_from_mu(w, mu, DEPTH_SCALE, spindle_speed_rpm=(100.0, 2000.0))
    assert d.asymptote == pytest.approx(runs_asymptote(r), rel=1e-12)


def test_runs_are_extended_to_the_zero_crossings_of_re_mu() -> None:
    """Each run of Re mu > 0 gets the zeros of the straight line through the samples on either
    side of its ends: there the depth is infinite, 1 / depth is 0 and epsilon = pi + 2 (+-pi / 2)
    = 0 modulo 2 pi (Im mu of either sign)."""
    w = np.array([10.0, 11.0, 12.0, 13.0, 14.0, 15.0, 16.0, 17.0])
    re = np.array([-1.0, -0.5, 1.5, 2.0, 1.0, -3.0, -1.0, -2.0])
    mu = re + 1j * np.array([-1.0, -2.0, -3.0, -1.0, 2.0, 1.0, 1.0, 1.0])
    (br,) = _branches(w, mu, DEPTH_SCALE)
    # 11 + 0.5 / (0.5 + 1.5) and 14 + 1 / (1 + 3)
    np.testing.assert_allclose(br.omega_rad_s, [11.25, 12.0, 13.0, 14.0, 14.25], rtol=1e-15)
    np.testing.assert_allclose(br.inverse_depth, [0.0, 3.0, 4.0, 2.0, 0.0], rtol=1e-15)
    np.testing.assert_array_equal(br.depth, [np.inf, DEPTH_SCALE / 1.5, DEPTH_SCALE / 2.0, DEPTH_SCALE / 1.0, np.inf])
    np.testing.assert_allclose(br.phase_rad, np.r_[0.0, eps_code(mu[2:5]), 0.0], rtol=1e-15, atol=1e-15)
    steps = np.diff(br.phase_unwrapped_rad)
    assert np.all(np.abs(steps) <= np.pi)  # continuous along omega
    np.testing.assert_allclose(np.exp(1j * br.phase_unwrapped_rad), np.exp(1j * br.phase_rad), atol=1e-12)


@pytest.mark.parametrize(("re", "omega"), [
    ([-1.0, 1.0, 3.0, -1.0], [0.5, 1.0, 2.0, 2.75]),   # a run from index 1 to n - 2: both ends extended
    ([1.0, 3.0], [0.0, 1.0]),                          # a run over the whole grid: nothing to extend
    ([2.0, 1.0, -1.0], [0.0, 1.0, 1.5]),               # from the first grid point
    ([-3.0, 1.0, 2.0], [0.75, 1.0, 2.0]),              # to the last grid point
])
def test_zero_crossings_at_either_end_of_the_grid(re: list[float], omega: list[float]) -> None:
    w = np.arange(len(re), dtype=float)
    (br,) = _branches(w, np.asarray(re) + 1j, DEPTH_SCALE)
    np.testing.assert_allclose(br.omega_rad_s, omega, rtol=1e-15)


def test_a_sample_with_re_mu_exactly_zero_ends_both_runs_at_it() -> None:
    # Re mu > 0 defines a run: the sample at 0 is the zero crossing of both, not a member
    w = np.array([1.0, 2.0, 3.0])
    brs = _branches(w, np.array([1.0, 0.0, 2.0]) - 1j, DEPTH_SCALE)
    assert [b.omega_rad_s.tolist() for b in brs] == [[1.0, 2.0], [2.0, 3.0]]


def test_a_lone_sample_without_neighbours_is_no_branch() -> None:
    # one frequency gives no phase slope, so no crossing can be located
    assert _branches(np.array([5.0]), np.array([1.0 - 1j]), DEPTH_SCALE) == []


# -- refusals and their boundaries -------------------------------------------------------------

def call(**kw):  # noqa: ANN003, ANN201 - test helper
    return lobes_from_mu(W, synthetic_mu(W), DEPTH_SCALE, **kw)


@pytest.mark.parametrize("lobes", [0, MAX_LOBES + 1])
def test_lobe_count_outside_its_range_is_refused(lobes: int) -> None:
    with pytest.raises(InvalidParameterError, match=f"between 1 and {MAX_LOBES}") as exc:
        call(lobes=lobes)
    assert exc.value.field == "lobes"


@pytest.mark.parametrize("points", [1, 100_001])
def test_envelope_points_outside_its_range_are_refused(points: int) -> None:
    with pytest.raises(InvalidParameterError, match="^envelope_points must be between 2 and 100000$") as exc:
        call(envelope_points=points, spindle_speed_rpm=(10.0, 100.0))
    assert exc.value.field == "points"


@pytest.mark.parametrize("points", [2, 100_000])
def test_envelope_points_at_the_ends_of_its_range_are_accepted(points: int) -> None:
    d = call(envelope_points=points, spindle_speed_rpm=(10.0, 100.0))
    assert len(d.envelope_speed_rpm) == points == len(d.envelope_b_lim)


@pytest.mark.parametrize("rng", [(float("inf"), 5000.0), (100.0, float("nan")), (float("nan"), float("inf"))])
def test_non_finite_speed_bound_is_refused_as_non_finite(rng: tuple[float, float]) -> None:
    with pytest.raises(NonFiniteError, match="^spindle_speed_rpm must be finite$") as exc:
        call(spindle_speed_rpm=rng)
    assert exc.value.field == "spindle_speed_rpm"


@pytest.mark.parametrize("rng", [(0.0, 100.0), (100.0, 100.0), (-5.0, 100.0)])
def test_empty_or_non_positive_speed_range_is_refused(rng: tuple[float, float]) -> None:
    with pytest.raises(InvalidParameterError, match="^spindle_speed_rpm must satisfy 0 < min < max$") as exc:
        call(spindle_speed_rpm=rng)
    assert exc.value.field == "spindle_speed_rpm"


def test_speed_range_below_one_rpm_is_accepted() -> None:
    d = call(spindle_speed_rpm=(0.5, 0.9), envelope_points=5)
    assert d.envelope_speed_rpm[0] == pytest.approx(0.5) and d.envelope_speed_rpm[-1] == pytest.approx(0.9)


# -- turning_lobes and its grid ---------------------------------------------------------------------

M, WN, ZETA = 0.8, 100.0, 0.001


def sys_mode(units: dict[str, str] | None = None) -> StateSpace:
    return StateSpace.from_arrays([[0.0, 1.0], [-WN**2, -2 * ZETA * WN]], [[0.0], [1.0 / M]], [[1.0, 0.0]],
                                  inputs=["w"], outputs=["y_t"], units=units or {"length": "m", "force": "N"})


def test_turning_grid_is_the_b_max_grid_four_times_finer() -> None:
    sys = sys_mode()
    w = turning_grid(sys)
    assert np.all(w > 0)
    assert w[0] == pytest.approx(1e-3 * WN, rel=1e-9)  # 1e-3 of the pole magnitude, kept below 1 rad/s
    # global part: 4 x 60 points a decade (the mode's own points lie within 60 half-bandwidths)
    log_part = w[(w >= 0.1) & (w < 50.0)]
    np.testing.assert_allclose(log_part, 0.1 * 10.0 ** (np.arange(log_part.size) / 240.0), rtol=1e-12)
    # modal part: 4 x 61 points on the sinh-stretched spacing around |lambda| and |Im lambda|
    lam = check_stable(sys)
    lam = lam[lam.imag > 0][0]
    sigma = -lam.real
    u = np.linspace(-1.0, 1.0, 244)
    for c in (abs(lam), abs(lam.imag)):
        pts = c + sigma * (60.0 * np.sinh(4.0 * u) / np.sinh(4.0))
        near = np.min(np.abs(w[None, :] - pts[:, None]), axis=1)
        assert np.all(near <= 1e-12 * c)


def test_turning_grid_refuses_an_unstable_model_naming_the_lobe_diagram() -> None:
    sys = StateSpace.from_arrays([[0.1, 50.0], [-50.0, 0.1]], [[0.0], [1.0]], [[1.0, 0.0]],
                                 inputs=["w"], outputs=["y_t"])
    with pytest.raises(UnstableModelError, match="^a lobe diagram needs a stable model"):
        turning_grid(sys)


def test_turning_lobes_defaults_teeth_and_lobe_count() -> None:
    d = turning_lobes(sys_mode(), teeth=3, lobes=4)
    assert d.teeth == 3
    assert [lobe.k for lobe in d.lobes] == [0, 1, 2, 3]
    assert len(d.envelope_speed_rpm) == 500


@pytest.mark.parametrize("kf", [0.0, -2.0])
def test_turning_lobes_refuses_a_non_positive_cutting_coefficient(kf: float) -> None:
    with pytest.raises(InvalidParameterError, match="> 0") as exc:
        turning_lobes(sys_mode(), cutting_coefficient=kf, spindle_speed_rpm=(100.0, 1000.0))
    assert exc.value.field == "cutting_coefficient"
