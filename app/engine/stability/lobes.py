"""Stability lobe diagrams for turning (one oriented transfer function).

At a chatter frequency omega with Re G(j omega) < 0 the regenerative loop
``1 + K_f b (1 - exp(-j omega tau)) G(j omega) = 0`` is marginally stable at the depth

    b_lim(omega) = -1 / (2 K_f Re G(j omega))

when the delay tau (one tooth or one revolution) satisfies omega tau = 2 pi k + epsilon
with the phase epsilon = 3 pi + 2 atan2(Im G, Re G) (reduced modulo 2 pi; for the usual
Im G < 0 this is the textbook epsilon in (pi, 2 pi)). Lobe k then lies at the spindle
speeds n_k = 60 omega / (N (2 pi k + epsilon)) rev/min for N teeth (N = 1 in turning).
The envelope over lobes at a speed is the smallest b_lim among the frequencies that meet
the phase condition there; its infimum over all speeds is b_max / K_f (the asymptote).

The same construction serves milling in the zero-order approximation
(:mod:`app.engine.stability.milling`): there the complex number whose real part sets the depth is
an eigenvalue of the averaged directional matrix times G, see :func:`lobes_from_mu`.

References
----------
Altintas, Y. (2012), *Manufacturing Automation*, 2nd ed., section 3.7, eqs. (3.49)-(3.53).
Schmitz, T. and Smith, K. S. (2009), *Machining Dynamics*, section 4.3.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from app.engine.core.errors import InvalidParameterError, NonFiniteError
from app.engine.core.jsonable import nullable
from app.engine.core.statespace import FloatArray, StateSpace
from app.engine.stability.bmax import (
    ChannelResponse,
    NoStabilityLimitError,
    b_max,
    check_stable,
    force_per_length_unit,
    omega_grid,
)

#: Largest number of lobes returned in one diagram.
MAX_LOBES = 400


@dataclass(frozen=True)
class Lobe:
    """One lobe: spindle speeds and limiting depths along its chatter frequencies."""

    k: int
    spindle_speed_rpm: tuple[float, ...]
    b_lim: tuple[float, ...]
    chatter_frequency_rad_s: tuple[float, ...]

    def to_dict(self) -> dict[str, Any]:
        return {
            "k": self.k,
            "spindle_speed_rpm": list(self.spindle_speed_rpm),
            "b_lim": list(self.b_lim),
            "chatter_frequency_rad_s": list(self.chatter_frequency_rad_s),
        }


@dataclass(frozen=True)
class LobeDiagram:
    """Lobes, their envelope on a speed grid and the asymptote.

    Attributes
    ----------
    lobes
        Lobes k = 0, 1, ... that reach the speed range.
    envelope_speed_rpm, envelope_b_lim
        The stability boundary (smallest b_lim over lobes) at each speed; ``inf`` where
        no chatter frequency meets the phase condition.
    asymptote
        The lowest b_lim over all speeds: b_max / K_f in turning.
    b_lim_unit
        Length in the model's units when a cutting coefficient was given, else force per
        length (then b_lim is K_f b, the source's b_K).
    teeth
        N in n = 60 omega / (N (2 pi k + epsilon)).
    """

    lobes: tuple[Lobe, ...]
    envelope_speed_rpm: tuple[float, ...]
    envelope_b_lim: tuple[float, ...]
    asymptote: float
    b_lim_unit: str
    teeth: int

    def to_dict(self) -> dict[str, Any]:
        return {
            "lobes": [lobe.to_dict() for lobe in self.lobes],
            "envelope": {
                "spindle_speed_rpm": list(self.envelope_speed_rpm),
                # nullable: no chatter frequency meets the phase condition there (no limit)
                "b_lim": [nullable(b) for b in self.envelope_b_lim],
            },
            "asymptote": self.asymptote,
            "b_lim_unit": self.b_lim_unit,
            "teeth": self.teeth,
        }

    def envelope_at(self, speed_rpm: float) -> float:
        """Linear interpolation of the envelope (for plotting only; use :func:`boundary_at`)."""
        return float(np.interp(speed_rpm, self.envelope_speed_rpm, self.envelope_b_lim))


@dataclass(frozen=True)
class _Branch:
    """A continuous piece of chatter frequencies with Re mu > 0."""

    omega_rad_s: FloatArray
    depth: FloatArray  # limiting depth at each omega (inf at an end where Re mu = 0)
    phase_rad: FloatArray  # epsilon in [0, 2 pi)
    phase_unwrapped_rad: FloatArray  # the same, continuous along omega
    inverse_depth: FloatArray  # 1 / depth = Re mu / depth_scale, smooth where depth is not


def _branches(omega: FloatArray, mu: npt.NDArray[np.complex128], depth_scale: float) -> list[_Branch]:
    """Split omega into runs with Re mu > 0; depth = depth_scale / Re mu there.

    Each run is extended to the zero crossings of Re mu on either side (located by linear
    interpolation of Re mu between the last grid point outside and the first inside), where
    the depth is infinite and epsilon = pi + 2 (+-pi / 2) = 0 modulo 2 pi. Without them the
    sliver of chatter frequencies between a resonance's zero crossing and the first grid
    point past it is lost: there epsilon sweeps fastest, and a lobe whose crossing falls in
    it disappears from the envelope (on the seed rig at the lowest K_D the envelope read
    12-22 times too high at some speeds on the 41-points-per-mode grid of the K_D sweep).
    """
    pos = mu.real > 0
    out: list[_Branch] = []
    i = 0
    n = omega.size
    while i < n:
        if not pos[i]:
            i += 1
            continue
        j = i
        while j + 1 < n and pos[j + 1]:
            j += 1
        w_run = omega[i:j + 1]
        q = mu.real[i:j + 1] / depth_scale
        eps = np.mod(np.pi + 2.0 * np.angle(mu[i:j + 1]), 2 * np.pi)
        if i > 0:
            w0 = _zero_crossing(omega[i - 1], mu.real[i - 1], omega[i], mu.real[i])
            if w0 < w_run[0]:
                w_run, q, eps = np.r_[w0, w_run], np.r_[0.0, q], np.r_[0.0, eps]
        if j + 1 < n:
            w0 = _zero_crossing(omega[j + 1], mu.real[j + 1], omega[j], mu.real[j])
            if w0 > w_run[-1]:
                w_run, q, eps = np.r_[w_run, w0], np.r_[q, 0.0], np.r_[eps, 0.0]
        if w_run.size > 1:
            depth = np.divide(1.0, q, out=np.full(q.shape, np.inf), where=q > 0)
            out.append(_Branch(w_run, depth, eps, np.unwrap(eps, period=2 * np.pi), q))
        i = j + 1
    return out


def _zero_crossing(w_out: float, re_out: float, w_in: float, re_in: float) -> float:
    """The zero of Re mu, linear between ``w_out`` (Re mu <= 0) and ``w_in`` (Re mu > 0)."""
    t = re_out / (re_out - re_in)  # in [0, 1)
    return float(w_out + t * (w_in - w_out))


def _check_speed_range(spindle_speed_rpm: tuple[float, float] | None) -> tuple[float, float] | None:
    if spindle_speed_rpm is None:
        return None
    if len(spindle_speed_rpm) != 2:
        raise InvalidParameterError("spindle_speed_rpm must be [min, max]", field="spindle_speed_rpm")
    lo, hi = float(spindle_speed_rpm[0]), float(spindle_speed_rpm[1])
    if not (np.isfinite(lo) and np.isfinite(hi)):
        raise NonFiniteError("spindle_speed_rpm must be finite", field="spindle_speed_rpm")
    if not 0 < lo < hi:
        raise InvalidParameterError("spindle_speed_rpm must satisfy 0 < min < max", field="spindle_speed_rpm")
    return lo, hi


def lobes_from_mu(
    omega_rad_s: npt.ArrayLike,
    mu: npt.ArrayLike,
    depth_scale: float,
    teeth: int = 1,
    spindle_speed_rpm: tuple[float, float] | None = None,
    lobes: int | None = None,
    envelope_points: int = 500,
    b_lim_unit: str = "",
    depth_cap_factor: float = 20.0,
) -> LobeDiagram:
    """Lobes from a complex ``mu(omega)`` with the boundary ``depth = depth_scale / Re mu``.

    The marginal condition is ``exp(-j omega tau) = -conj(mu) / mu``, i.e.
    omega tau = 2 pi k + epsilon with epsilon = (pi + 2 arg mu) mod 2 pi. Turning has
    mu = -G and depth_scale = 1 / (2 K_f); milling (zero-order) has mu an eigenvalue of
    [alpha_0][G] and depth_scale = 2 pi / (N K_t).

    Parameters
    ----------
    omega_rad_s
        Ascending chatter-frequency grid, shape (F,) or (F,) per branch column.
    mu
        Shape (F,) or (F, r) for r eigenvalue branches (each column continuous in omega).
    depth_scale
        See above.
    teeth
        N (1 for turning).
    spindle_speed_rpm
        [min, max] of the envelope and of the lobes kept; default: from the lowest
        speed of lobe ``lobes`` (or 20 lobes) to 1.2 x the highest speed of lobe 0.
    lobes
        Number of lobes (k = 0 .. lobes-1) returned; default: all that reach the range.
    envelope_points
        Number of speeds of the envelope (log spaced).
    depth_cap_factor
        Lobes list only chatter frequencies whose depth is below this multiple of the
        asymptote (far above it, near-zero Re mu at high frequencies adds nothing to a
        diagram); the envelope is not capped.
    """
    w = np.asarray(omega_rad_s, dtype=np.float64)
    m = np.asarray(mu, dtype=np.complex128)
    if m.ndim == 1:
        m = m[:, None]
    if teeth < 1:
        raise InvalidParameterError("teeth must be at least 1", field="teeth")
    if lobes is not None and not 1 <= lobes <= MAX_LOBES:
        raise InvalidParameterError(f"lobes must be between 1 and {MAX_LOBES}", field="lobes")
    if envelope_points < 2 or envelope_points > 100_000:
        raise InvalidParameterError("envelope_points must be between 2 and 100000", field="points")
    rng = _check_speed_range(spindle_speed_rpm)
    branches: list[_Branch] = []
    for col in range(m.shape[1]):
        branches.extend(_branches(w, m[:, col], depth_scale))
    if not branches:
        raise NoStabilityLimitError("no chatter frequency has a finite limiting depth", field="output")
    asym = float(min(b.depth.min() for b in branches))

    def speed(br: _Branch, k: int) -> FloatArray:
        with np.errstate(divide="ignore"):
            return 60.0 * br.omega_rad_s / (teeth * (2 * np.pi * k + br.phase_rad))

    if rng is None:
        tops, bottoms = [], []
        kmax = (lobes or 20) - 1
        for b in branches:
            keep = (b.phase_rad > 1e-9) & (b.depth <= depth_cap_factor * asym)
            if np.any(keep):
                tops.append(float(np.max(speed(b, 0)[keep])))
                bottoms.append(float(np.min(speed(b, kmax)[keep])))
        if not tops:
            raise NoStabilityLimitError("no chatter frequency has a finite limiting depth", field="output")
        rng = (min(bottoms), 1.2 * max(tops))
    lo, hi = rng
    # lobes that reach [lo, hi]
    lobe_list: list[Lobe] = []
    k = 0
    while k < MAX_LOBES and (lobes is None or k < lobes):
        pieces_n, pieces_b, pieces_w = [], [], []
        below_all = True
        for br in branches:
            n_k = speed(br, k)
            ok = np.isfinite(n_k) & (n_k > 0)
            if np.any(ok & (n_k >= lo) & (br.depth <= depth_cap_factor * asym)):
                below_all = False
            sel = ok & (n_k >= lo) & (n_k <= hi) & (br.depth <= depth_cap_factor * asym)
            if np.any(sel):
                pieces_n.append(n_k[sel])
                pieces_b.append(br.depth[sel])
                pieces_w.append(br.omega_rad_s[sel])
        if below_all and k > 0:
            break
        if pieces_n:
            lobe_list.append(Lobe(k, tuple(np.concatenate(pieces_n).tolist()),
                                  tuple(np.concatenate(pieces_b).tolist()),
                                  tuple(np.concatenate(pieces_w).tolist())))
        k += 1
    speeds = np.logspace(np.log10(lo), np.log10(hi), envelope_points)
    env = boundary_at(speeds, branches, teeth)
    return LobeDiagram(tuple(lobe_list), tuple(speeds.tolist()), tuple(env.tolist()), asym, b_lim_unit, teeth)


def boundary_at(speed_rpm: npt.ArrayLike, branches: list[_Branch], teeth: int) -> FloatArray:
    """The stability boundary at given speeds: the smallest depth over the chatter
    frequencies meeting omega tau = 2 pi k + epsilon, tau = 60 / (N n).

    Crossings of (omega tau - epsilon) / 2 pi with integers are located between grid
    points and 1 / depth (proportional to Re mu, smooth also where the depth is infinite
    at a branch's end) is interpolated linearly there. At low speeds one grid step can
    cross several integers (several lobes); 1 / depth is linear in the crossed integer
    along the step, so the smallest depth is at the lowest or the highest one, and both
    are taken.
    """
    n = np.atleast_1d(np.asarray(speed_rpm, dtype=np.float64))
    tau = 60.0 / (teeth * n)
    out = np.full(n.size, np.inf)
    for br in branches:
        # (F, S) phase function; crossings of integers between neighbouring omegas
        h = (br.omega_rad_s[:, None] * tau[None, :] - br.phase_unwrapped_rad[:, None]) / (2 * np.pi)
        fl = np.floor(h)
        cross = fl[1:] != fl[:-1]
        if not np.any(cross):
            continue
        fi, si = np.nonzero(cross)
        h0, h1 = h[fi, si], h[fi + 1, si]
        f0, f1 = fl[fi, si], fl[fi + 1, si]
        # the integers crossed are min(f0, f1) + 1 ... max(f0, f1); the interpolated 1 / depth
        # is linear in the integer, so the smallest depth is at one of the two ends. Every
        # crossing is a valid lobe: omega tau > 0 > epsilon - 2 pi, so omega tau - epsilon
        # in 2 pi Z means k >= 0.
        for target in (np.maximum(f0, f1), np.minimum(f0, f1) + 1.0):
            t = np.clip((target - h0) / np.where(h1 != h0, h1 - h0, 1.0), 0.0, 1.0)
            q = br.inverse_depth[fi] + t * (br.inverse_depth[fi + 1] - br.inverse_depth[fi])
            np.minimum.at(out, si, np.divide(1.0, q, out=np.full(q.shape, np.inf), where=q > 0))
    return out


def turning_grid(sys: StateSpace, density: int = 4) -> FloatArray:
    """Chatter-frequency grid for lobes: the b_max grid, refined ``density`` times."""
    poles = check_stable(sys, "a lobe diagram")
    w = omega_grid(poles, per_mode=61 * density, per_decade=60 * density)
    return w[w > 0]


def turning_lobes(
    sys: StateSpace,
    output: str = "y_t",
    input: str = "w",
    cutting_coefficient: float | None = None,
    teeth: int = 1,
    spindle_speed_rpm: tuple[float, float] | None = None,
    lobes: int | None = None,
    envelope_points: int = 500,
) -> LobeDiagram:
    """Turning stability lobes of one channel of a stable model.

    Parameters
    ----------
    sys
        A stable model; ``output``/``input`` pick G (displacement per force).
    cutting_coefficient
        K_f in the model's force per length squared; b_lim is then a depth in the
        model's length unit, else K_f b in force per length (as b_max).
    teeth, spindle_speed_rpm, lobes, envelope_points
        See :func:`lobes_from_mu`.

    Returns
    -------
    LobeDiagram
        Its ``asymptote`` equals b_max (over K_f), computed exactly by
        :func:`app.engine.stability.bmax.b_max` rather than taken from the grid.

    Raises
    ------
    UnknownChannelError, UnstableModelError, NoStabilityLimitError
        As :func:`app.engine.stability.bmax.b_max`.
    """
    bm = b_max(sys, output, input, cutting_coefficient)
    sub = sys.select([output], [input])
    w = turning_grid(sub)
    w = np.unique(np.concatenate([w, [bm.chatter_frequency_rad_s]]))
    g = ChannelResponse(sub).value(w)
    kf = 1.0 if cutting_coefficient is None else float(cutting_coefficient)
    unit = sub.units.get("length", "m") if cutting_coefficient is not None else force_per_length_unit(sub.units)
    diagram = lobes_from_mu(w, -g, 1.0 / (2.0 * kf), teeth, spindle_speed_rpm, lobes, envelope_points, unit)
    exact = bm.b_max / kf
    return LobeDiagram(diagram.lobes, diagram.envelope_speed_rpm, diagram.envelope_b_lim, exact,
                       unit, teeth)


__all__ = ["Lobe", "LobeDiagram", "boundary_at", "lobes_from_mu", "turning_grid", "turning_lobes"]
