"""Zero-order milling lobes (app/engine/stability/milling.py) pinned against the documented
construction computed here (issue 18, docs/testing.md): the cutting window from the engagement
geometry, [alpha_0] as an adaptive quadrature of the force model, and every lobe point at
a_lim = 2 pi / (N K_t Re mu), n = 60 omega / (N (2 pi k + epsilon)) for an eigenvalue mu of
[alpha_0][G] with G in closed form; the refusals with their fields and messages.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.integrate

from app.engine.core.errors import (
    DimensionMismatchError,
    InvalidParameterError,
    NonFiniteError,
    UnstableModelError,
)
from app.engine.core.statespace import StateSpace
from app.engine.stability.bmax import check_stable, omega_grid
from app.engine.stability.milling import (
    MillingSetup,
    _track_pairs,
    averaged_directional_matrix,
    milling_lobes,
    milling_lobes_frf,
)

# two modes, x (feed) and y (normal), coupled a little so that the cross terms matter
KX, KY, MASS, ZX, ZY = 3.0e6, 5.0e6, 0.6, 0.03, 0.02


def g_closed(w: np.ndarray) -> np.ndarray:
    """(F, 2, 2) receptance of the model below, by a dense solve of (K - w^2 M + j w C) per w."""
    K = np.array([[KX, -4.0e5], [-4.0e5, KY]])
    Cd = np.diag([2 * ZX * np.sqrt(KX * MASS), 2 * ZY * np.sqrt(KY * MASS)])
    return np.linalg.inv(K[None] - (w**2)[:, None, None] * MASS * np.eye(2)[None] + 1j * w[:, None, None] * Cd[None])


def two_mode() -> StateSpace:
    K = np.array([[KX, -4.0e5], [-4.0e5, KY]])
    Cd = np.diag([2 * ZX * np.sqrt(KX * MASS), 2 * ZY * np.sqrt(KY * MASS)])
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [-K / MASS, -Cd / MASS]])
    B = np.vstack([np.zeros((2, 2)), np.eye(2) / MASS])
    return StateSpace.from_arrays(A, B, np.eye(2, 4), inputs=["Fx", "Fy"], outputs=["x", "y"],
                                  units={"length": "mm", "force": "N"})


def window_quadrature(setup: MillingSetup) -> np.ndarray:
    """[alpha_0] = 2 int over the window of the force projection (Altintas and Budak, eq. 12)."""
    st, ex = setup.angles_rad()
    kr = setup.K_r

    def q(phi: float, i: int, j: int) -> float:
        s, c = np.sin(phi), np.cos(phi)
        return float(np.array([[-(c + kr * s) * s, -(c + kr * s) * c], [(s - kr * c) * s, (s - kr * c) * c]])[i, j])

    return np.array([[2 * scipy.integrate.quad(q, st, ex, args=(i, j), epsabs=1e-13)[0] for j in range(2)]
                     for i in range(2)])


def test_cutting_window_from_the_engagement_geometry() -> None:
    # a tooth at angle phi (from y, in the rotation direction) sits at y = (D / 2) cos phi; up
    # milling engages the width a_e from y = D / 2 (phi = 0), down milling up to y = -D / 2 (pi)
    for r in (0.05, 0.3, 0.5, 0.8):
        st, ex = MillingSetup(2, 1.0, 0.3, r, "up").angles_rad()
        assert st == 0.0 and 0.5 * (1 - np.cos(ex)) == pytest.approx(r, rel=1e-12)
        st, ex = MillingSetup(2, 1.0, 0.3, r, "down").angles_rad()
        assert ex == np.pi and 0.5 * (1 + np.cos(st)) == pytest.approx(r, rel=1e-12)
    for mode in ("up", "down"):
        assert MillingSetup(2, 1.0, 0.3, 1.0, mode).angles_rad() == (0.0, np.pi)  # type: ignore[arg-type]
    assert MillingSetup(2, 1.0, 0.3, 0.3).mode == "down"


@pytest.mark.parametrize(("imm", "mode", "kr"), [(1.0, "down", 0.3), (0.4, "up", 0.6), (0.25, "down", 0.0),
                                                 (0.7, "up", 1.2)])
def test_directional_matrix_is_the_quadrature_of_the_force_model(imm: float, mode: str, kr: float) -> None:
    setup = MillingSetup(3, 7.0, kr, imm, mode)  # type: ignore[arg-type]
    np.testing.assert_allclose(averaged_directional_matrix(setup), window_quadrature(setup), rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize(("kwargs", "error", "field", "message"), [
    ({"teeth": 0}, InvalidParameterError, "milling.teeth", "^teeth must be a whole number >= 1$"),
    ({"teeth": 2.0}, InvalidParameterError, "milling.teeth", "^teeth must be a whole number >= 1$"),
    ({"K_t": float("nan")}, NonFiniteError, "milling.K_t", "^K_t must be finite$"),
    ({"K_r": float("inf")}, NonFiniteError, "milling.K_r", "^K_r must be finite$"),
    ({"radial_immersion": float("nan")}, NonFiniteError, "milling.radial_immersion",
     "^radial_immersion must be finite$"),
    ({"K_t": 0.0}, InvalidParameterError, "milling.K_t", "^K_t must be > 0$"),
    ({"K_r": -1e-9}, InvalidParameterError, "milling.K_r", "^K_r must be >= 0$"),
    ({"radial_immersion": 0.0}, InvalidParameterError, "milling.radial_immersion",
     r"^radial_immersion a_e/D must be in \(0, 1\]$"),
    ({"radial_immersion": 1.0 + 1e-12}, InvalidParameterError, "milling.radial_immersion",
     r"^radial_immersion a_e/D must be in \(0, 1\]$"),
    ({"mode": "climb"}, InvalidParameterError, "milling.mode", "^mode must be 'up' or 'down'$"),
])
def test_setup_refusals(kwargs, error, field, message) -> None:  # noqa: ANN001
    args = {"teeth": 2, "K_t": 1e8, "K_r": 0.3, "radial_immersion": 0.5, "mode": "down"} | kwargs
    with pytest.raises(error, match=message) as exc:
        MillingSetup(**args)
    assert exc.value.field == field


def test_setup_accepts_its_bounds_and_numpy_integers() -> None:
    MillingSetup(np.int64(1), 1e-3, 0.0, 1.0, "up")  # type: ignore[arg-type]
    s = MillingSetup(3, 2e8, 0.25, 0.5, "up")
    assert s.to_dict() == {"teeth": 3, "K_t": 2e8, "K_r": 0.25, "radial_immersion": 0.5, "mode": "up"}
    assert type(MillingSetup(np.int64(2), 1.0, 0.0, 1.0).to_dict()["teeth"]) is int  # type: ignore[arg-type]


def test_track_pairs_follows_two_crossing_curves() -> None:
    t = np.linspace(0.0, 1.0, 60)
    a = (1.0 - t) + 0.2j * t          # the two curves come close (not equal) in the middle
    b = t + 0.02 - 0.1j * t
    rng = np.random.default_rng(3)
    swap = rng.random(t.size) < 0.5
    swap[0] = swap[-1] = False  # the first row is the reference; the last is far from it
    shuffled = np.where(swap[:, None], np.stack([b, a], 1), np.stack([a, b], 1))
    out = _track_pairs(shuffled)
    np.testing.assert_array_equal(out, np.stack([a, b], 1))
    np.testing.assert_array_equal(shuffled[swap][:, 0], b[swap])  # the input is not modified


@pytest.mark.parametrize("points", [30, 12])
def test_track_pairs_through_a_near_crossing_on_a_coarse_grid(points: int) -> None:
    # real parts cross while the imaginary parts stay 0.04 apart: a step moves each curve by
    # about its distance to the other near the crossing
    t = np.linspace(0.0, 1.0, points)
    a = t + 0.02j + 0.3j * t**2
    b = 1.0 - t - 0.02j
    rng = np.random.default_rng(points)
    swap = rng.random(t.size) < 0.5
    swap[0] = False
    shuffled = np.where(swap[:, None], np.stack([b, a], 1), np.stack([a, b], 1))
    np.testing.assert_array_equal(_track_pairs(shuffled), np.stack([a, b], 1))


def expected_points(w: np.ndarray, mu: np.ndarray, setup: MillingSetup, k: int) -> tuple[np.ndarray, np.ndarray]:
    """(speed, depth) of lobe k at chatter frequencies w for eigenvalue values mu (Re mu > 0)."""
    eps = np.mod(np.pi + 2 * np.angle(mu), 2 * np.pi)
    return 60.0 * w / (setup.teeth * (2 * np.pi * k + eps)), 2 * np.pi / (setup.teeth * setup.K_t * mu.real)


def check_lobes(diagram, setup: MillingSetup, eigs) -> int:  # noqa: ANN001
    """Every lobe point lies on one eigenvalue's curve; returns the number of points checked."""
    count = 0
    for lobe in diagram.lobes:
        w = np.asarray(lobe.chatter_frequency_rad_s)
        mus = eigs(w)  # (F, r)
        ok = np.zeros(w.size, dtype=bool)
        for col in range(mus.shape[1]):
            n, a = expected_points(w, mus[:, col], setup, lobe.k)
            ok |= (np.abs(np.asarray(lobe.spindle_speed_rpm) - n) <= 1e-8 * n) & \
                  (np.abs(np.asarray(lobe.b_lim) - a) <= 1e-8 * np.abs(a))
        assert np.all(ok), lobe.k
        count += w.size
    return count


W = np.linspace(1500.0, 4500.0, 3001)


@pytest.mark.parametrize("direction", ["x", "y"])
def test_one_direction_lobes_follow_alpha_times_g(direction: str) -> None:
    setup = MillingSetup(3, 6e8, 0.4, 0.5, "up")
    alpha = averaged_directional_matrix(setup)
    i = 0 if direction == "x" else 1
    g = g_closed(W)[:, i, i]
    kw = {"G_xx": g} if direction == "x" else {"G_xx": None, "G_yy": g}
    d = milling_lobes_frf(W, setup, spindle_speed_rpm=(3000.0, 30000.0), envelope_points=50,
                          length_unit="mm", **kw)
    # the other eigenvalue of [alpha_0][G] is 0 (a rigid direction)
    assert check_lobes(d, setup, lambda w: (alpha[i, i] * g_closed(w)[:, i, i])[:, None]) > 100
    re = alpha[i, i] * g
    assert d.asymptote == pytest.approx(float(np.min(2 * np.pi / (3 * 6e8 * re.real[re.real > 0]))), rel=1e-12)
    assert d.teeth == 3 and d.b_lim_unit == "mm"


def test_two_direction_lobes_with_cross_terms() -> None:
    setup = MillingSetup(2, 5e8, 0.3, 0.6, "down")
    alpha = averaged_directional_matrix(setup)
    g = g_closed(W)
    gxy = g[:, 0, 1] * (1 + 0.5j)  # unequal cross terms: swapping them changes [alpha_0][G]
    gyx = g[:, 1, 0] * (1 - 0.3j)
    d = milling_lobes_frf(W, setup, g[:, 0, 0], g[:, 1, 1], gxy, gyx, spindle_speed_rpm=(3000.0, 30000.0),
                          envelope_points=50)

    def eigs(w: np.ndarray) -> np.ndarray:
        idx = np.searchsorted(W, w)
        G = np.stack([np.stack([g[idx, 0, 0], gxy[idx]], -1), np.stack([gyx[idx], g[idx, 1, 1]], -1)], -2)
        return np.linalg.eigvals(alpha[None] @ G)

    assert check_lobes(d, setup, eigs) > 100
    assert d.b_lim_unit == ""
    assert (d.envelope_speed_rpm[0], d.envelope_speed_rpm[-1]) == pytest.approx((3000.0, 30000.0), rel=1e-12)
    assert len(d.envelope_speed_rpm) == 50
    few = milling_lobes_frf(W, setup, g[:, 0, 0], g[:, 1, 1], gxy, gyx, spindle_speed_rpm=(3000.0, 30000.0),
                            lobes=2)
    assert [lobe.k for lobe in few.lobes] == [0, 1] and len(few.envelope_speed_rpm) == 500


def test_model_lobes_take_the_channels_and_the_length_unit() -> None:
    setup = MillingSetup(2, 5e8, 0.3, 0.6, "down")
    alpha = averaged_directional_matrix(setup)
    d = milling_lobes(two_mode(), setup, ("x", "Fx"), ("y", "Fy"), spindle_speed_rpm=(4000.0, 30000.0),
                      envelope_points=20)
    assert check_lobes(d, setup, lambda w: np.linalg.eigvals(alpha[None] @ g_closed(w))) > 100
    assert d.b_lim_unit == "mm"
    assert (d.envelope_speed_rpm[0], d.envelope_speed_rpm[-1]) == pytest.approx((4000.0, 30000.0), rel=1e-12)
    # the chatter frequencies are those of the b_max grid, four times finer (as turning_grid)
    grid = omega_grid(check_stable(two_mode(), "x"), per_mode=241, per_decade=240)
    used = np.unique(np.concatenate([lobe.chatter_frequency_rad_s for lobe in d.lobes]))
    assert np.all(np.isin(used, grid)) and used.size > 100
    few = milling_lobes(two_mode(), setup, ("x", "Fx"), ("y", "Fy"), spindle_speed_rpm=(4000.0, 30000.0), lobes=3)
    assert [lobe.k for lobe in few.lobes] == [0, 1, 2] and len(few.envelope_speed_rpm) == 500
    dy = milling_lobes(two_mode(), setup, None, ("y", "Fy"), spindle_speed_rpm=(4000.0, 30000.0),
                       envelope_points=20)
    assert check_lobes(dy, setup, lambda w: (alpha[1, 1] * g_closed_one(w, "y"))[:, None]) > 50
    dx = milling_lobes(two_mode(), setup, ("y", "Fy"), None, spindle_speed_rpm=(4000.0, 30000.0),
                       envelope_points=20)
    assert check_lobes(dx, setup, lambda w: (alpha[0, 0] * g_closed_one(w, "y"))[:, None]) > 50
    plain = StateSpace.from_arrays(two_mode().A, two_mode().B, two_mode().C, inputs=["Fx", "Fy"], outputs=["x", "y"])
    assert milling_lobes(plain, setup, ("x", "Fx"), spindle_speed_rpm=(4000.0, 30000.0),
                         envelope_points=20).b_lim_unit == "m"


def g_closed_one(w: np.ndarray, out: str) -> np.ndarray:
    i = 0 if out == "x" else 1
    return g_closed(w)[:, i, i]


def test_model_lobes_refusals() -> None:
    setup = MillingSetup(2, 5e8, 0.3, 0.6)
    with pytest.raises(InvalidParameterError, match="^at least one direction is needed$") as exc:
        milling_lobes(two_mode(), setup, None, None)
    assert exc.value.field == "milling.x_channel"
    unstable = StateSpace.from_arrays([[0.0, 1.0], [-1e4, 5.0]], [[0.0], [1.0]], [[1.0, 0.0]],
                                      inputs=["F"], outputs=["x"])
    with pytest.raises(UnstableModelError, match="^a lobe diagram needs a stable model; "):
        milling_lobes(unstable, setup, ("x", "F"))


@pytest.mark.parametrize(("omega", "error", "message"), [
    ([1.0, 2.0], DimensionMismatchError, "^omega_rad_s must be a list of at least 3 frequencies$"),
    ([[1.0, 2.0, 3.0]], DimensionMismatchError, "^omega_rad_s must be a list of at least 3 frequencies$"),
    ([1.0, 3.0, 2.0], InvalidParameterError, "^omega_rad_s must be finite and strictly ascending$"),
    ([1.0, 2.0, 2.0], InvalidParameterError, "^omega_rad_s must be finite and strictly ascending$"),
    ([1.0, 2.0, np.nan], InvalidParameterError, "^omega_rad_s must be finite and strictly ascending$"),
])
def test_frf_grid_refusals(omega, error, message) -> None:  # noqa: ANN001
    g = np.ones(np.asarray(omega).size, dtype=complex)
    with pytest.raises(error, match=message) as exc:
        milling_lobes_frf(omega, MillingSetup(2, 1.0, 0.3, 0.5), g)
    assert exc.value.field == "milling.omega_rad_s"


def test_slow_model_keeps_frequencies_below_one_rad_s() -> None:
    """The same construction for a structure at 0.5 rad/s (time scaled): no frequency is dropped."""
    wn, z, m = 0.5, 0.05, 2.0
    sys = StateSpace.from_arrays([[0.0, 1.0], [-wn**2, -2 * z * wn]], [[0.0], [1.0 / m]], [[1.0, 0.0]],
                                 inputs=["F"], outputs=["x"])
    setup = MillingSetup(2, 3.0, 0.3, 1.0)
    alpha = averaged_directional_matrix(setup)

    def eigs(w: np.ndarray) -> np.ndarray:
        return (alpha[0, 0] / (m * ((1j * w) ** 2 + 2 * z * wn * 1j * w + wn**2)))[:, None]

    d = milling_lobes(sys, setup, ("x", "F"), spindle_speed_rpm=(0.5, 5.0), envelope_points=10)
    assert check_lobes(d, setup, eigs) > 50
    below = [w for lobe in d.lobes for w in lobe.chatter_frequency_rad_s if w < 1.0]
    assert len(below) > 50


def test_frf_refusals() -> None:
    setup = MillingSetup(2, 1.0, 0.3, 0.5)
    w = np.array([1.0, 2.0, 3.0])
    with pytest.raises(InvalidParameterError, match=r"^at least one direction \(G_xx or G_yy\) is needed$") as exc:
        milling_lobes_frf(w, setup, None, None, np.ones(3))
    assert exc.value.field == "milling.G_xx"
    with pytest.raises(DimensionMismatchError, match=r"^G_xy has shape \(2,\); expected \(3,\) like omega$") as exc:
        milling_lobes_frf(w, setup, np.ones(3), None, np.ones(2))
    assert exc.value.field == "milling.G_xy"
    with pytest.raises(NonFiniteError, match="^G_yx must be finite$") as exc:
        milling_lobes_frf(w, setup, np.ones(3), None, None, [1.0, np.inf, 1.0])
    assert exc.value.field == "milling.G_yx"
    with pytest.raises(DimensionMismatchError, match=r"^G_xx has shape \(4,\); expected \(3,\) like omega$") as exc:
        milling_lobes_frf(w, setup, np.ones(4))
    assert exc.value.field == "milling.G_xx"
    with pytest.raises(NonFiniteError, match="^G_xx must be finite$") as exc:
        milling_lobes_frf(w, setup, [np.nan, 1.0, 1.0])
    assert exc.value.field == "milling.G_xx"
    with pytest.raises(NonFiniteError, match="^G_yy must be finite$") as exc:
        milling_lobes_frf(w, setup, None, [1.0, np.nan, 1.0])
    assert exc.value.field == "milling.G_yy"
