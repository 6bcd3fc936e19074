"""Stability of the regenerative delay equation itself, by semi-discretisation.

An independent check of the lobe diagrams (:mod:`app.engine.stability.lobes`,
:mod:`app.engine.stability.milling`): instead of a frequency-domain boundary, the time-periodic
delay-differential equation of the cutting process

    dx/dt = A x(t) + B F(t),   F(t) = depth W(t) (y(t) - y(t - tau)),   y = C x

is discretised over one principal period and its Floquet multipliers are computed; the
process is stable when all lie inside the unit circle. In turning W = -K_f (constant);
in milling W(t) is the sum over the teeth in cut of the explicit force projection

    F_x = -K_t a h (cos phi + K_r sin phi),   F_y = K_t a h (sin phi - K_r cos phi),
    h = dx sin phi + dy cos phi,

averaged over each discretisation interval by Gauss-Legendre quadrature on the part of
the interval inside the cutting window (the zero-order lobes use the closed-form
averages over the whole window instead).

The first-order semi-discretisation keeps the undelayed part exact (matrix exponential
of each interval's constant coefficients) and interpolates the delayed state linearly
between grid points; the monodromy matrix acts on [x_i, y_{i-1}, ..., y_{i-m}].

References
----------
Insperger, T. and Stepan, G. (2004), "Updated semi-discretization method for periodic
delay-differential equations with discrete delay", Int. J. Numer. Meth. Engng 61,
117-141 (1-DOF milling benchmark: omega_n = 922 x 2 pi rad/s, zeta = 0.011, m = 0.03993
kg, K_t = 6e8 N/m^2, K_n = 2e8 N/m^2, 2 teeth).
Insperger, T. and Stepan, G. (2002), "Semi-discretization method for delayed systems",
Int. J. Numer. Meth. Engng 55, 503-518.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg

from app.engine.core.errors import InvalidParameterError
from app.engine.core.statespace import ComplexArray, FloatArray, StateSpace
from app.engine.stability.milling import MillingSetup

_GAUSS_X, _GAUSS_W = np.polynomial.legendre.leggauss(6)


@dataclass(frozen=True)
class DelayStability:
    """Floquet verdict of one (spindle speed, depth) point."""

    stable: bool
    spectral_radius: float
    critical_multiplier: complex
    steps: int

    def to_dict(self) -> dict[str, Any]:
        return {"stable": self.stable, "spectral_radius": self.spectral_radius,
                "critical_multiplier": [self.critical_multiplier.real, self.critical_multiplier.imag],
                "steps": self.steps}


def monodromy_multipliers(
    A: FloatArray,
    B: FloatArray,
    C: FloatArray,
    W_average: Callable[[float, float], FloatArray],
    depth: float,
    tau_s: float,
    steps: int,
) -> ComplexArray:
    """Floquet multipliers of dx/dt = A x + B depth W(t) (C x(t) - C x(t - tau)).

    W must be tau-periodic (any constant W is). ``W_average(t0, t1)`` returns the mean of
    W over [t0, t1], shape (inputs, outputs).
    """
    n = A.shape[0]
    p = C.shape[0]
    m = int(steps)
    dt = tau_s / m
    d = n + m * p
    phi = np.eye(d)
    for i in range(m):
        Wi = W_average(i * dt, (i + 1) * dt)
        BW = depth * B @ Wi  # (n, p)
        Ai = A + BW @ C
        Gi = -BW
        big = np.zeros((n + 2 * p, n + 2 * p))
        big[:n, :n] = Ai
        big[:n, n : n + p] = Gi
        big[n : n + p, n + p :] = np.eye(p)
        E = scipy.linalg.expm(big * dt)
        P, g0, g1 = E[:n, :n], E[:n, n : n + p], E[:n, n + p :]
        # x_{i+1} = P x_i + (g0 - g1/dt) y_{i-m} + (g1/dt) y_{i-m+1}
        old_top = phi[:n]
        last = phi[n + (m - 1) * p : n + m * p]  # y_{i-m}
        nxt = phi[n + (m - 2) * p : n + (m - 1) * p] if m > 1 else C @ old_top  # y_{i-m+1}
        new = np.empty_like(phi)
        new[:n] = P @ old_top + (g0 - g1 / dt) @ last + (g1 / dt) @ nxt
        new[n : n + p] = C @ old_top
        if m > 1:
            new[n + p :] = phi[n : n + (m - 1) * p]
        phi = new
    return np.linalg.eigvals(phi).astype(np.complex128)


def _verdict(mult: ComplexArray, steps: int) -> DelayStability:
    k = int(np.argmax(np.abs(mult)))
    rho = float(np.abs(mult[k]))
    return DelayStability(rho < 1.0, rho, complex(mult[k]), steps)


def _steps_for(sys: StateSpace, tau_s: float, steps: int | None, per_period: int = 24,
               minimum: int = 40, maximum: int = 600) -> int:
    if steps is not None:
        if steps < 2:
            raise InvalidParameterError("steps must be at least 2", field="steps")
        return int(steps)
    wmax = float(np.max(np.abs(np.linalg.eigvals(sys.A)))) if sys.n_states else 1.0
    # resolve the fastest structural mode below a few kHz: the delayed state is
    # interpolated linearly, so a vibration period needs some tens of points
    want = int(np.ceil(per_period * tau_s * wmax / (2 * np.pi)))
    return int(min(maximum, max(minimum, want)))


def turning_stability(
    sys: StateSpace,
    spindle_speed_rpm: float,
    depth: float,
    cutting_coefficient: float = 1.0,
    output: str = "y_t",
    input: str = "w",
    teeth: int = 1,
    steps: int | None = None,
) -> DelayStability:
    """Stability of turning at one (speed, depth): w = -K_f b (y(t) - y(t - tau)).

    Parameters
    ----------
    depth
        b in the model's length unit (or K_f b in force per length when
        ``cutting_coefficient`` is 1, as b_max).
    """
    if spindle_speed_rpm <= 0 or depth < 0:
        raise InvalidParameterError("speed must be > 0 and depth >= 0", field="spindle_speed_rpm")
    sub = sys.select([output], [input])
    if np.any(sub.D != 0):
        raise InvalidParameterError("the delay check needs a strictly proper channel (D = 0)", field="model")
    tau = 60.0 / (teeth * spindle_speed_rpm)
    m = _steps_for(sub, tau, steps)
    W = np.array([[-float(cutting_coefficient)]])
    mult = monodromy_multipliers(sub.A, sub.B, sub.C, lambda a, b: W, depth, tau, m)
    return _verdict(mult, m)


def _milling_W(setup: MillingSetup, speed_rpm: float, directions: tuple[str, ...]) -> Callable[[float, float], FloatArray]:
    """Mean over [t0, t1] of the explicit periodic force matrix (inputs x outputs)."""
    omega_spindle = 2 * np.pi * speed_rpm / 60.0
    st, ex = setup.angles_rad()
    kt, kr, N = setup.K_t, setup.K_r, setup.teeth
    idx = [{"x": 0, "y": 1}[d] for d in directions]

    def q(phi: FloatArray) -> FloatArray:
        s, c = np.sin(phi), np.cos(phi)
        fx = -kt * (c + kr * s)
        fy = kt * (s - kr * c)
        # F = K_t a [fx; fy] h with h = [s, c] . [dx, dy]
        out = np.empty(phi.shape + (2, 2))
        out[..., 0, 0], out[..., 0, 1] = fx * s, fx * c
        out[..., 1, 0], out[..., 1, 1] = fy * s, fy * c
        return out

    def mean(t0: float, t1: float) -> FloatArray:
        total = np.zeros((2, 2))
        for j in range(N):
            a = omega_spindle * t0 + 2 * np.pi * j / N
            b = omega_spindle * t1 + 2 * np.pi * j / N
            shift = np.floor(a / (2 * np.pi)) * 2 * np.pi
            a, b = a - shift, b - shift
            for base in (0.0, 2 * np.pi):  # the interval may run past 2 pi
                lo, hi = max(a, st + base), min(b, ex + base)
                if hi > lo:
                    xs = 0.5 * (hi - lo) * _GAUSS_X + 0.5 * (hi + lo)
                    total += 0.5 * (hi - lo) * np.tensordot(_GAUSS_W, q(xs), axes=(0, 0))
        total /= omega_spindle * (t1 - t0)
        return total[np.ix_(idx, idx)]

    return mean


def milling_channels(sys: StateSpace, x_channel: tuple[str, str] | None, y_channel: tuple[str, str] | None,
                     what: str) -> tuple[tuple[str, ...], StateSpace]:
    """The directions present (``("x",)``, ``("y",)`` or both) and the model cut to their channels.

    Raises InvalidParameterError for no direction (``field="milling.x_channel"``) or a channel
    with a feedthrough D != 0 (``field="model"``), which ``what`` (the method, for the message)
    cannot handle.
    """
    dirs = tuple(d for d, ch in (("x", x_channel), ("y", y_channel)) if ch is not None)
    if not dirs:
        raise InvalidParameterError("at least one direction is needed", field="milling.x_channel")
    chans = [ch for ch in (x_channel, y_channel) if ch is not None]
    sub = sys.select([c[0] for c in chans], [c[1] for c in chans])
    if np.any(sub.D != 0):
        raise InvalidParameterError(f"{what} needs strictly proper channels (D = 0)", field="model")
    return dirs, sub


def milling_stability(
    sys: StateSpace,
    setup: MillingSetup,
    spindle_speed_rpm: float,
    depth: float,
    x_channel: tuple[str, str] | None,
    y_channel: tuple[str, str] | None = None,
    steps: int | None = None,
) -> DelayStability:
    """Stability of milling at one (speed, axial depth), by semi-discretisation.

    Parameters
    ----------
    x_channel, y_channel
        ``(output, input)`` of the feed and normal directions (None: rigid).
    depth
        Axial depth a in the model's length unit (K_t in force per length squared).
    """
    if spindle_speed_rpm <= 0 or depth < 0:
        raise InvalidParameterError("speed must be > 0 and depth >= 0", field="spindle_speed_rpm")
    dirs, sub = milling_channels(sys, x_channel, y_channel, "the delay check")
    tau = 60.0 / (setup.teeth * spindle_speed_rpm)
    m = _steps_for(sub, tau, steps)
    W = _milling_W(setup, spindle_speed_rpm, dirs)
    mult = monodromy_multipliers(sub.A, sub.B, sub.C, W, depth, tau, m)
    return _verdict(mult, m)


def single_mode(m_kg: float, omega_n_rad_s: float, zeta: float, output: str = "x",
                input: str = "F", units: dict[str, str] | None = None) -> StateSpace:
    """A one-degree-of-freedom model 1 / (m s^2 + c s + k) (the benchmark's structure)."""
    k = m_kg * omega_n_rad_s**2
    c = 2 * zeta * m_kg * omega_n_rad_s
    return StateSpace.from_arrays([[0.0, 1.0], [-k / m_kg, -c / m_kg]], [[0.0], [1.0 / m_kg]],
                                  [[1.0, 0.0]], inputs=[input], outputs=[output], units=units)


__all__ = ["DelayStability", "milling_stability", "monodromy_multipliers", "single_mode",
           "turning_stability"]
