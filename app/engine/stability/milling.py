"""Milling stability lobes in the zero-order approximation (Altintas and Budak 1995).

The cutting force of a milling cutter with N teeth, tangential and radial cutting
coefficients K_t and K_r = K_n / K_t, at axial depth a is periodic in the tooth
angle. Averaging the directional coefficients over the cutting window
[phi_st, phi_ex] gives the time-invariant matrix [alpha_0], and the characteristic
equation ``det(I + Lambda [alpha_0][G(j omega)]) = 0`` with
``Lambda = -(N a K_t / 4 pi)(1 - exp(-j omega T))``. For an eigenvalue mu of
[alpha_0][G]:

    a_lim = 2 pi / (N K_t Re mu),       omega T = 2 pi k + epsilon,
    epsilon = (pi + 2 arg mu) mod 2 pi, n = 60 / (N T) rev/min,

which is Altintas and Budak's a_lim = -(2 pi Lambda_R / (N K_t)) (1 + kappa^2),
epsilon = pi - 2 atan(kappa) written with mu = -1 / Lambda.

Angles are measured from the y axis (normal to the feed x) in the cutter's direction of
rotation: up milling cuts from phi_st = 0 to phi_ex = arccos(1 - 2 a_e / D), down
milling from arccos(2 a_e / D - 1) to pi; slotting (a_e = D) from 0 to pi.

The approximation is accurate for slotting and moderate immersion and misses the
period-doubling (flip) lobes of low radial immersion; :mod:`app.engine.stability.delay` decides
stability of the periodic delay equation itself (semi-discretisation).

References
----------
Altintas, Y. and Budak, E. (1995), "Analytical prediction of stability lobes in
milling", CIRP Annals 44(1), 357-362, eqs. (9)-(21).
Altintas, Y. (2012), *Manufacturing Automation*, 2nd ed., section 3.8.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import numpy.typing as npt

from app.engine.core.errors import DimensionMismatchError, InvalidParameterError, NonFiniteError
from app.engine.core.frequency import evaluator
from app.engine.core.statespace import FloatArray, StateSpace
from app.engine.stability.bmax import check_stable, omega_grid
from app.engine.stability.lobes import LobeDiagram, lobes_from_mu


@dataclass(frozen=True)
class MillingSetup:
    """Cutter and engagement.

    Attributes
    ----------
    teeth
        Number of teeth N.
    K_t
        Tangential cutting coefficient, force per length squared in the model's units.
    K_r
        Radial-to-tangential ratio K_n / K_t (dimensionless).
    radial_immersion
        a_e / D in (0, 1]; 1 is slotting.
    mode
        ``"down"`` (climb) or ``"up"`` (conventional) milling.
    """

    teeth: int
    K_t: float
    K_r: float
    radial_immersion: float
    mode: Literal["up", "down"] = "down"

    def __post_init__(self) -> None:
        if not isinstance(self.teeth, int | np.integer) or self.teeth < 1:
            raise InvalidParameterError("teeth must be a whole number >= 1", field="milling.teeth")
        for name in ("K_t", "K_r", "radial_immersion"):
            v = getattr(self, name)
            if not np.isfinite(v):
                raise NonFiniteError(f"{name} must be finite", field=f"milling.{name}")
        if self.K_t <= 0:
            raise InvalidParameterError("K_t must be > 0", field="milling.K_t")
        if self.K_r < 0:
            raise InvalidParameterError("K_r must be >= 0", field="milling.K_r")
        if not 0 < self.radial_immersion <= 1:
            raise InvalidParameterError("radial_immersion a_e/D must be in (0, 1]",
                                        field="milling.radial_immersion")
        if self.mode not in ("up", "down"):
            raise InvalidParameterError("mode must be 'up' or 'down'", field="milling.mode")

    def angles_rad(self) -> tuple[float, float]:
        """Entry and exit angles (phi_st, phi_ex)."""
        r = float(self.radial_immersion)
        if r >= 1.0:
            return 0.0, float(np.pi)
        if self.mode == "up":
            return 0.0, float(np.arccos(1.0 - 2.0 * r))
        return float(np.arccos(2.0 * r - 1.0)), float(np.pi)

    def to_dict(self) -> dict[str, Any]:
        return {"teeth": int(self.teeth), "K_t": self.K_t, "K_r": self.K_r,
                "radial_immersion": self.radial_immersion, "mode": self.mode}


def averaged_directional_matrix(setup: MillingSetup) -> FloatArray:
    """[alpha_0] of Altintas and Budak (1995), eq. (12): 2x2, rows/cols (x, y).

    alpha_xx = 1/2 [cos 2phi - 2 K_r phi + K_r sin 2phi], alpha_xy = 1/2 [-sin 2phi - 2phi
    + K_r cos 2phi], alpha_yx = 1/2 [-sin 2phi + 2phi + K_r cos 2phi], alpha_yy = 1/2
    [-cos 2phi - 2 K_r phi - K_r sin 2phi], each evaluated from phi_st to phi_ex.
    """
    st, ex = setup.angles_rad()
    kr = setup.K_r

    def prim(p: float) -> FloatArray:
        c2, s2 = np.cos(2 * p), np.sin(2 * p)
        return 0.5 * np.array([
            [c2 - 2 * kr * p + kr * s2, -s2 - 2 * p + kr * c2],
            [-s2 + 2 * p + kr * c2, -c2 - 2 * kr * p - kr * s2],
        ])

    return prim(ex) - prim(st)


def _check_frf(name: str, g: npt.ArrayLike | None, size: int) -> npt.NDArray[np.complex128]:
    if g is None:
        return np.zeros(size, dtype=np.complex128)
    arr = np.asarray(g, dtype=np.complex128)
    if arr.shape != (size,):
        raise DimensionMismatchError(f"{name} has shape {arr.shape}; expected ({size},) like omega",
                                     field=f"milling.{name}")
    if not np.all(np.isfinite(arr)):
        raise NonFiniteError(f"{name} must be finite", field=f"milling.{name}")
    return arr


def _track_pairs(mu: npt.NDArray[np.complex128]) -> npt.NDArray[np.complex128]:
    """Order the two eigenvalues per frequency so that each column is continuous."""
    out = mu.copy()
    for i in range(1, out.shape[0]):
        a, b = out[i]
        keep = abs(a - out[i - 1, 0]) + abs(b - out[i - 1, 1])
        swap = abs(b - out[i - 1, 0]) + abs(a - out[i - 1, 1])
        if swap < keep:
            out[i] = b, a
    return out


def milling_lobes_frf(
    omega_rad_s: npt.ArrayLike,
    setup: MillingSetup,
    G_xx: npt.ArrayLike | None,
    G_yy: npt.ArrayLike | None = None,
    G_xy: npt.ArrayLike | None = None,
    G_yx: npt.ArrayLike | None = None,
    spindle_speed_rpm: tuple[float, float] | None = None,
    lobes: int | None = None,
    envelope_points: int = 500,
    length_unit: str = "",
) -> LobeDiagram:
    """Zero-order milling lobes from transfer functions sampled at ``omega_rad_s``.

    Parameters
    ----------
    omega_rad_s
        Ascending frequencies, shape (F,), fine enough to resolve the modes (a
        measured FRF's own grid, or :func:`milling_lobes` for a model).
    setup
        Cutter and engagement.
    G_xx, G_yy, G_xy, G_yx
        Displacement per force in the feed (x) and normal (y) directions and the cross
        terms, shape (F,) each, in the model's length/force; a direction left None is
        rigid.

    Returns
    -------
    LobeDiagram
        b_lim is the axial depth a_lim in length units (of K_t's force/length^2).
    """
    w = np.asarray(omega_rad_s, dtype=np.float64)
    if w.ndim != 1 or w.size < 3:
        raise DimensionMismatchError("omega_rad_s must be a list of at least 3 frequencies",
                                     field="milling.omega_rad_s")
    if not np.all(np.isfinite(w)) or np.any(np.diff(w) <= 0):
        raise InvalidParameterError("omega_rad_s must be finite and strictly ascending",
                                    field="milling.omega_rad_s")
    if G_xx is None and G_yy is None:
        raise InvalidParameterError("at least one direction (G_xx or G_yy) is needed",
                                    field="milling.G_xx")
    gxx = _check_frf("G_xx", G_xx, w.size)
    gyy = _check_frf("G_yy", G_yy, w.size)
    gxy = _check_frf("G_xy", G_xy, w.size)
    gyx = _check_frf("G_yx", G_yx, w.size)
    alpha = averaged_directional_matrix(setup)
    G = np.empty((w.size, 2, 2), dtype=np.complex128)
    G[:, 0, 0], G[:, 0, 1], G[:, 1, 0], G[:, 1, 1] = gxx, gxy, gyx, gyy
    mu = np.linalg.eigvals(alpha[None, :, :] @ G).astype(np.complex128)
    mu = _track_pairs(mu)
    scale = 2.0 * np.pi / (setup.teeth * setup.K_t)
    return lobes_from_mu(w, mu, scale, setup.teeth, spindle_speed_rpm, lobes, envelope_points, length_unit)


def milling_lobes(
    sys: StateSpace,
    setup: MillingSetup,
    x_channel: tuple[str, str] | None,
    y_channel: tuple[str, str] | None = None,
    spindle_speed_rpm: tuple[float, float] | None = None,
    lobes: int | None = None,
    envelope_points: int = 500,
) -> LobeDiagram:
    """Zero-order milling lobes of a stable model.

    Parameters
    ----------
    sys
        The model (displacements per forces in its units).
    setup
        Cutter and engagement; K_t in the model's force per length squared.
    x_channel, y_channel
        ``(output, input)`` names of the feed (x) and normal (y) directions, e.g.
        ``("y_t", "w")``; None for a rigid direction. When both are given the cross
        terms (x output per y input and vice versa) are taken from the model too.

    Returns
    -------
    LobeDiagram
        Depth a_lim in the model's length unit.
    """
    if x_channel is None and y_channel is None:
        raise InvalidParameterError("at least one direction is needed", field="milling.x_channel")
    outs = [c[0] for c in (x_channel, y_channel) if c is not None]
    ins = [c[1] for c in (x_channel, y_channel) if c is not None]
    sub = sys.select(outs, ins)
    poles = check_stable(sub, "a lobe diagram")
    w = omega_grid(poles, per_mode=241, per_decade=240)
    w = w[w > 0]
    F = evaluator(sub).at(w)
    if x_channel is not None and y_channel is not None:
        gxx, gxy, gyx, gyy = F[0, 0], F[0, 1], F[1, 0], F[1, 1]
    elif x_channel is not None:
        gxx, gxy, gyx, gyy = F[0, 0], None, None, None
    else:
        gxx, gxy, gyx, gyy = None, None, None, F[0, 0]
    return milling_lobes_frf(w, setup, gxx, gyy, gxy, gyx, spindle_speed_rpm, lobes, envelope_points,
                             sub.units.get("length", "m"))


__all__ = ["MillingSetup", "averaged_directional_matrix", "milling_lobes", "milling_lobes_frf"]
