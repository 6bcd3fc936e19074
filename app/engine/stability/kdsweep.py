"""A dense K_D sweep of a rig for interactive design: poles, damping, b_max, FRF, lobes.

The browser design page moves a K_D slider over a rig's gain range and redraws the root
locus with the current poles, the tool-mode damping and b_max against K_D, the cutting
FRF g_yt,w and the turning lobes. All of it is computed here once per rig, on one K_D
grid that contains the rig's base K_D, the optimal-damping K_D and the b_max-optimal
K_D of :func:`app.engine.stability.pdopt.pd_optimum` exactly, so the page shows the
figures of ``hilstab rig pd-optimum`` at those gains and never interpolates a number.

* Poles: :func:`app.engine.stability.rootlocus.affine_root_locus` over the grid
  (secular-equation continuation, checked against a direct ``eig`` of A(K_D) at a
  sample of gains), branches labelled tool bending and pitching at the base K_D.
* b_max: the Sherman-Morrison form of g_yt,w at each K_D from four open-loop modal sums
  (as in :mod:`app.engine.stability.pdopt`), each minimum of Re G checked against a
  dense direct solve of the full closed loop at its chatter frequency (1e-7 relative).
* Lobes: :func:`app.engine.stability.lobes.lobes_from_mu` with mu = -G (turning, one
  tooth) on the same frequency grid, the spindle-speed range fixed by the base design.

References
----------
Source, section 5.3, Figs. 5.7-5.9; eqs. (5.7)-(5.9), (5.15).
Altintas, Y. and Budak, E. (1995), "Analytical prediction of stability lobes in
milling", CIRP Annals 44(1), 357-362 (the lobe condition).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from app.engine.core.errors import InvalidParameterError, UnstableModelError
from app.engine.core.statespace import ComplexArray, FloatArray
from app.engine.core.threads import blas_threads
from app.engine.stability.bmax import force_per_length_unit, omega_grid
from app.engine.stability.lobes import lobes_from_mu
from app.engine.stability.pdopt import _b_max_fast, _KdChannel, _verify_b, pd_optimum
from app.engine.stability.rootlocus import affine_root_locus, label_branches, rank_one_factor

#: Largest K_D grid of a sweep.
MAX_POINTS = 401
#: Relative agreement of each fast b_max with the dense direct solve (as pd_optimum).
B_MAX_VERIFY_RTOL = 1e-7


@dataclass(frozen=True)
class KDSweep:
    """Everything the design page draws, on one K_D grid.

    Attributes
    ----------
    kd_Ns_per_m
        Ascending K_D grid (N s/m), shape (G,): ``points`` evenly spaced gains plus the
        base, optimal-damping and b_max-optimal K_D.
    kd_base, kd_opt, kd_for_max_b_max
        The rig's K_D, the K_D of maximal tool-mode damping, the K_D of maximal b_max.
    poles
        Closed-loop poles (rad/s) of the branches within ``radius_rad_s``, shape (G, r);
        column j is branch j, continuous in K_D; ``labels`` names them.
    zeros, open_loop_poles
        Transmission zeros of the K_D loop (where the branches end) and poles at K_D = 0,
        within the radius.
    pinning_zero
        The zero the tool branch approaches at large K_D (the pinning of section 5.3).
    tool_zeta
        Damping ratio of the tool bending pole at each K_D.
    b_max, chatter_frequency_rad_s
        b_max = -1 / (2 min Re g_yt,w) in ``b_max_unit`` and the frequency of the minimum.
    frf_omega_rad_s, frf
        The cutting FRF at each K_D on a log grid, shape (G, F), in the model's units.
    lobe_speed_rpm, lobe_b_lim
        Turning-lobe envelope (stability boundary, K_f b in force per length) at each
        K_D, shape (G, S); ``inf`` where no chatter frequency meets the phase condition.
    """

    kd_Ns_per_m: FloatArray
    kd_base: float
    kd_opt: float
    kd_for_max_b_max: float
    zeta_opt: float
    b_max_base: float
    b_max_at_opt: float
    b_max_max: float
    b_max_unit: str
    poles: ComplexArray
    labels: tuple[str | None, ...]
    n_branches_total: int
    zeros: ComplexArray
    open_loop_poles: ComplexArray
    pinning_zero: complex | None
    tool_zeta: FloatArray
    b_max: FloatArray
    chatter_frequency_rad_s: FloatArray
    frf_omega_rad_s: FloatArray
    frf: ComplexArray
    frf_unit: str
    output: str
    input: str
    lobe_speed_rpm: FloatArray
    lobe_b_lim: FloatArray
    radius_rad_s: float
    direct_check_max_rel_error: float
    direct_check_gains: int

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready; ``None`` for an infinite lobe boundary."""

        def cl(z: ComplexArray) -> list[dict[str, float]]:
            return [{"real": float(v.real), "imag": float(v.imag)} for v in z]

        lob = np.where(np.isfinite(self.lobe_b_lim), self.lobe_b_lim, np.nan)
        return {
            "kd_Ns_per_m": self.kd_Ns_per_m.tolist(),
            "kd_unit": "N s/m",
            "kd_base": self.kd_base,
            "kd_opt": self.kd_opt,
            "kd_for_max_b_max": self.kd_for_max_b_max,
            "zeta_opt": self.zeta_opt,
            "b_max_base": self.b_max_base,
            "b_max_at_opt": self.b_max_at_opt,
            "b_max_max": self.b_max_max,
            "b_max_unit": self.b_max_unit,
            "branches": [{"label": self.labels[j], "real": self.poles[:, j].real.tolist(),
                          "imag": self.poles[:, j].imag.tolist()} for j in range(self.poles.shape[1])],
            "n_branches_total": self.n_branches_total,
            "zeros": cl(self.zeros),
            "open_loop_poles": cl(self.open_loop_poles),
            "pinning_zero": None if self.pinning_zero is None else
            {"real": self.pinning_zero.real, "imag": self.pinning_zero.imag},
            "tool_zeta": self.tool_zeta.tolist(),
            "b_max": self.b_max.tolist(),
            "chatter_frequency_rad_s": self.chatter_frequency_rad_s.tolist(),
            "frf": {"output": self.output, "input": self.input, "unit": self.frf_unit,
                    "omega_rad_s": self.frf_omega_rad_s.tolist(),
                    "real": self.frf.real.tolist(), "imag": self.frf.imag.tolist()},
            "lobes": {"spindle_speed_rpm": self.lobe_speed_rpm.tolist(), "b_lim_unit": self.b_max_unit,
                      "b_lim": [[None if np.isnan(v) else float(v) for v in row] for row in lob]},
            "radius_rad_s": self.radius_rad_s,
            "direct_check_max_rel_error": self.direct_check_max_rel_error,
            "direct_check_gains": self.direct_check_gains,
            "b_max_verify_rtol": B_MAX_VERIFY_RTOL,
        }


def kd_sweep(
    rig: Any,
    kd_min: float | None = None,
    kd_max: float | None = None,
    points: int = 121,
    output: str = "y_t",
    input: str = "w",
    radius_rad_s: float | None = None,
    frf_points: int = 300,
    lobe_points: int = 200,
) -> KDSweep:
    """Poles, tool-mode damping, b_max, FRF and lobe envelope of a rig over a K_D grid.

    Parameters
    ----------
    rig
        A built rig (:class:`app.engine.structure.rig.RigModel`) with a PD loop on its first
        actuator and an identified tool bending mode.
    kd_min, kd_max
        Range in N s/m; default that of :func:`app.engine.stability.pdopt.pd_optimum`
        (2 % to 5 x the base K_D, extended while the damping maximum sits at the end).
    points
        Evenly spaced gains (the three named K_D are added), 3 to ``MAX_POINTS``.
    output, input
        The cutting channel (default g_yt,w).
    radius_rad_s
        Branches, zeros and open-loop poles within this distance of the origin are
        returned (default 4 x |tool pole|, the band of the tool and pitching modes).
    frf_points, lobe_points
        Frequencies of the returned FRF and spindle speeds of the lobe envelope.

    Raises
    ------
    InvalidParameterError
        Bad range or sizes, no PD loop, no tool mode.
    UnstableModelError
        The closed loop is unstable at a grid K_D (b_max undefined there).
    NotConvergedError
        A fast b_max disagrees with the direct solve.
    """
    if not 3 <= points <= MAX_POINTS:
        raise InvalidParameterError(f"points must be between 3 and {MAX_POINTS}", field="points")
    if not 10 <= frf_points <= 2000:
        raise InvalidParameterError("frf_points must be between 10 and 2000", field="frf_points")
    if not 10 <= lobe_points <= 2000:
        raise InvalidParameterError("lobe_points must be between 10 and 2000", field="lobe_points")
    opt = pd_optimum(rig, kd_min, kd_max, 41, output, input)
    with blas_threads():
        return _sweep(rig, opt, points, output, input, radius_rad_s, frf_points, lobe_points)


def _sweep(rig: Any, opt: Any, points: int, output: str, input: str, radius_rad_s: float | None,
           frf_points: int, lobe_points: int) -> KDSweep:
    A0, A1 = rig.kd_affine()
    lo, hi = opt.kd_range
    grid = np.unique(np.concatenate([np.linspace(lo, hi, points), [opt.kd_base, opt.kd_opt, opt.kd_for_max_b_max]]))
    tool = rig.tool_mode.pole
    tool = complex(tool.real, abs(tool.imag))
    radius = 4.0 * abs(tool) if radius_rad_s is None else float(radius_rad_s)
    if not radius > 0:
        raise InvalidParameterError("radius_rad_s must be > 0", field="radius_rad_s")
    named = {m.kind: complex(m.pole.real, abs(m.pole.imag)) for m in rig.modes if m.kind in ("tool_bending", "pitching")}
    locus = affine_root_locus(A0, A1, grid, gain_name="kd_Ns_per_m", radius_rad_s=radius, check_gains=12)
    locus = label_branches(locus, opt.kd_base, named)
    rows = np.searchsorted(locus.gains, grid)
    if not np.array_equal(locus.gains[rows], grid):  # the locus keeps every requested gain
        raise InvalidParameterError("the root locus lost a requested K_D", field="points")
    all_poles = locus.poles[rows]
    unstable = np.flatnonzero(np.any(all_poles.real >= 0, axis=1))
    if unstable.size:
        k = float(grid[unstable[0]])
        raise UnstableModelError(f"the closed loop is unstable at K_D = {k:.6g} N s/m; b_max is undefined there",
                                 field="kd_max")
    vis = locus.visible_branches()
    poles = all_poles[:, vis]
    labels = tuple(locus.labels[j] for j in vis)
    tool_branch = locus.branch("tool_bending")[rows]
    tool_zeta = -tool_branch.real / np.abs(tool_branch)

    fac = rank_one_factor(A1)
    if fac is None:
        raise InvalidParameterError("K_D does not enter the closed loop as a rank-one term", field="actuators[0]")
    b, c = fac
    model = rig.model
    ii, oi = model.input_index(input), model.output_index(output)
    ch = _KdChannel(A0, b, c, model.B[:, ii], model.C[oi, :], float(model.D[oi, ii]))
    # b_max grid: placed by the poles of the band at every 8th gain and at the named K_D
    # (pd_optimum places it by the poles of a 41-gain locus over the same range)
    named_rows = np.searchsorted(grid, [opt.kd_base, opt.kd_opt, opt.kd_for_max_b_max])
    placed = np.concatenate([poles[::8].ravel(), poles[named_rows].ravel(), poles[-1], [tool]])
    w = omega_grid(placed, per_mode=41, per_decade=60)
    w = w[(w > 0) & (w <= 50.0 * abs(tool))]
    g, dg = ch.sums(w)
    near = np.abs(poles[0])
    w_lo = max(0.2 * float(np.min(near[near > 0])) if np.any(near > 0) else 1.0, 1e-3)
    w_frf = np.geomspace(w_lo, min(radius, 10.0 * abs(tool)), frf_points)
    gf, dgf = ch.sums(w_frf)

    bm = np.empty(grid.size)
    wc = np.empty(grid.size)
    frf = np.empty((grid.size, frf_points), dtype=np.complex128)
    G_all = np.empty((grid.size, w.size), dtype=np.complex128)
    for i, K in enumerate(grid):
        m, w_c = _b_max_fast(ch, float(K), w, g, dg)
        _verify_b(ch, float(K), w_c, m)
        bm[i], wc[i] = -1.0 / (2.0 * m), w_c
        G_all[i] = ch.closed(float(K), g, dg, ch.d)[0]
        frf[i] = ch.closed(float(K), gf, dgf, ch.d)[0]
    base_i = int(np.flatnonzero(grid == opt.kd_base)[0])
    # lobes of the chatter frequencies in the band of the page (the locus radius)
    band = w <= radius
    base_diagram = lobes_from_mu(w[band], -G_all[base_i, band], 0.5, 1, None, 12, lobe_points)
    rng = (base_diagram.envelope_speed_rpm[0], base_diagram.envelope_speed_rpm[-1])
    env = np.empty((grid.size, lobe_points))
    for i in range(grid.size):
        env[i] = lobes_from_mu(w[band], -G_all[i, band], 0.5, 1, rng, 12, lobe_points).envelope_b_lim
    unit = force_per_length_unit(model.units)
    length, force = model.units.get("length", "m"), model.units.get("force", "N")
    return KDSweep(
        kd_Ns_per_m=grid, kd_base=opt.kd_base, kd_opt=opt.kd_opt, kd_for_max_b_max=opt.kd_for_max_b_max,
        zeta_opt=opt.zeta_opt, b_max_base=float(bm[base_i]),
        b_max_at_opt=float(bm[int(np.flatnonzero(grid == opt.kd_opt)[0])]),
        b_max_max=float(bm[int(np.flatnonzero(grid == opt.kd_for_max_b_max)[0])]), b_max_unit=unit,
        poles=poles, labels=labels, n_branches_total=int(locus.poles.shape[1]),
        zeros=locus.zeros[np.abs(locus.zeros) <= radius],
        open_loop_poles=locus.open_loop_poles[np.abs(locus.open_loop_poles) <= radius],
        pinning_zero=opt.pinning_zero, tool_zeta=tool_zeta, b_max=bm, chatter_frequency_rad_s=wc,
        frf_omega_rad_s=w_frf, frf=frf, frf_unit=f"{length}/{force}", output=output, input=input,
        lobe_speed_rpm=np.asarray(base_diagram.envelope_speed_rpm), lobe_b_lim=env, radius_rad_s=radius,
        direct_check_max_rel_error=locus.direct_check_max_rel_error, direct_check_gains=locus.direct_check_gains,
    )


__all__ = ["MAX_POINTS", "KDSweep", "kd_sweep"]
