"""Modes: an unmodelled resonance, or an existing mode at another frequency or damping.

* ``unmodeled_mode`` {omega_rad_s, zeta} with residues: a resonance in the residual
  for which the model has no pole. The pole pair ``lambda = -zeta omega +/- j omega
  sqrt(1 - zeta^2)`` contributes ``R / (s - lambda) + conj(R) / (s - conj(lambda))``
  with a rank-one residue matrix ``R = c b^T`` (one mode seen through the outputs ``c``
  and excited by the inputs ``b``), which a two-state block realises exactly. The
  initial guess reads omega off the residual's peak; for fixed (omega, zeta) the
  per-channel residues are linear (variable projection, Golub and Pereyra 1973), and
  a rank-one factorisation of them starts the full fit.
* ``mode_shift`` {mode_index, omega_rad_s, zeta}: mode ``mode_index`` of the model
  (its oscillatory modes counted from the lowest natural frequency, from 0) moved
  to another pole with its residues kept. In the modal form of section 5.4.1
  (eq. 5.11) the model is ``sum_k R_k / (s - lambda_k) + D``; the shift replaces one
  term of that sum, and in state space ``A' = A + 2 Re(delta v w^T)`` moves that one
  eigenvalue by ``delta`` and keeps every eigenvector, hence every residue. A
  stiffness, mass, dimension or material error shows up like this first.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.signal import find_peaks

from app.engine.core import modes
from app.engine.core.statespace import ComplexArray, FloatArray, StateSpace
from app.engine.diagnose.base import Components, Effect, Kind, Parts, register
from app.engine.diagnose.residual import Shared

#: Damping ratios above this are not a resonance the data can pin down.
ZETA_MAX = 0.5
#: An "unmodelled" mode closer than this (relative frequency, or the model mode's
#: damping ratio if larger) to a mode of the model is that mode misfitted.
NEAR_MODE = 0.03


def pole(omega: float, zeta: float) -> complex:
    """Upper pole of ``s^2 + 2 zeta omega s + omega^2`` (underdamped, zeta < 1)."""
    return complex(-zeta * omega, omega * np.sqrt(max(1.0 - zeta * zeta, 0.0)))


def pair_term(R: ComplexArray | complex, lam: complex, s: ComplexArray) -> ComplexArray:
    """``R / (s - lambda) + conj(R) / (s - conj(lambda))``: a real mode's response."""
    return R / (s - lam) + np.conj(R) / (s - np.conj(lam))


# ---------------------------------------------------------------------------------------
# unmodelled mode


def _unpack(eff: Effect, theta: FloatArray) -> tuple[float, float, ComplexArray, ComplexArray]:
    p, m, g = eff.data["p"], eff.data["m"], eff.data["gauge"]
    w, z = float(theta[0]), float(theta[1])
    c = theta[2 : 2 + p] + 1j * theta[2 + p : 2 + 2 * p]
    rest = theta[2 + 2 * p :]
    b = np.ones(m, dtype=np.complex128)
    others = [k for k in range(m) if k != g]
    if others:
        b[others] = rest[: len(others)] + 1j * rest[len(others) :]
    return w, z, c, b


class UnmodeledMode(Kind):
    kind = "unmodeled_mode"

    def components(self, eff: Effect, theta: FloatArray, sh: Shared) -> Components:
        w, z, c, b = _unpack(eff, theta)
        R = c[sh.out_idx] * b[sh.in_idx]
        return Components(add=pair_term(R, pole(w, z), sh.s))

    def bounds(self, eff: Effect, sh: Shared) -> tuple[FloatArray, FloatArray]:
        n = len(eff.theta)
        lo = np.full(n, -np.inf)
        hi = np.full(n, np.inf)
        lo[0], hi[0] = 0.5 * float(sh.omega_rad_s.min()), 2.0 * float(sh.omega_rad_s.max())
        lo[1], hi[1] = 1e-5, 0.95
        return lo, hi

    def parameters(self, eff: Effect, theta: FloatArray) -> dict[str, Any]:
        w, z, c, b = _unpack(eff, theta)
        residues = []
        for oi, o in enumerate(eff.data["outputs"]):
            for ii, i in enumerate(eff.data["inputs"]):
                r = c[oi] * b[ii]
                residues.append({"output": o, "input": i, "real": float(r.real), "imag": float(r.imag)})
        return {"omega_rad_s": w, "zeta": z, "residues": residues}

    def plausibility(self, eff: Effect, sh: Shared) -> str | None:
        w, z = eff.theta[0], eff.theta[1]
        lo, hi = float(sh.omega_rad_s.min()), float(sh.omega_rad_s.max())
        if not lo <= w <= hi:
            return f"omega = {w:.4g} rad/s lies outside the measured band [{lo:.4g}, {hi:.4g}] rad/s"
        if z > ZETA_MAX:
            return f"zeta = {z:.3g} is above {ZETA_MAX}: not a resonance"
        for mi, (wk, zk) in enumerate(eff.data.get("model_modes", [])):
            if abs(w - wk) <= max(NEAR_MODE, zk) * wk:
                return (f"the model has a mode there (mode {mi} at {wk:.4g} rad/s, zeta {zk:.3g}): "
                        "a misfit of that mode, not a mode the model lacks")
        return None

    def evidence(self, eff: Effect, sh: Shared) -> str:
        w, z = eff.theta[0], eff.theta[1]
        return (f"the residual has a resonance at {w:.4g} rad/s (zeta {z:.3g}) for which the model has no pole")


register(UnmodeledMode())


def _mode_basis(sh: Shared, parts: Parts, lam: complex) -> tuple[ComplexArray, ComplexArray]:
    """Per-point responses of unit real and imaginary residue, through the current In and Out."""
    oi = parts.out_mult * parts.in_mult
    p1 = 1.0 / (sh.s - lam)
    p2 = 1.0 / (sh.s - np.conj(lam))
    return oi * (p1 + p2), oi * (1j * p1 - 1j * p2)


def _channel_residues(sh: Shared, R: ComplexArray, b1: ComplexArray, b2: ComplexArray) -> tuple[ComplexArray, float]:
    """Best per-channel complex residue for basis (b1, b2) by weighted least squares, and its chi-square."""
    wt = 1.0 / sh.sigma**2
    K = len(sh.channels)
    idx = sh.chan_idx

    def dot(u: ComplexArray, v: ComplexArray) -> FloatArray:
        return np.bincount(idx, weights=wt * (np.conj(u) * v).real, minlength=K).astype(np.float64)

    a11, a12, a22 = dot(b1, b1), dot(b1, b2), dot(b2, b2)
    r1, r2 = dot(b1, R), dot(b2, R)
    det = a11 * a22 - a12 * a12
    det = np.where(np.abs(det) > 1e-300, det, 1e-300)
    x = (a22 * r1 - a12 * r2) / det
    y = (a11 * r2 - a12 * r1) / det
    fit = x[idx] * b1 + y[idx] * b2
    e = (R - fit) / sh.sigma
    return x + 1j * y, float(2.0 * np.sum(e.real**2 + e.imag**2))


def _rank_one(sh: Shared, Rk: ComplexArray) -> tuple[ComplexArray, ComplexArray, int]:
    """Rank-one ``c b^T`` through the per-channel residues (alternating least squares on the
    measured entries); ``b`` is scaled to 1 at its largest entry (the gauge)."""
    p, m = len(sh.outputs), len(sh.inputs)
    M = np.zeros((p, m), dtype=np.complex128)
    W = np.zeros((p, m))
    for k, (o, i) in enumerate(sh.channels):
        M[sh.outputs.index(o), sh.inputs.index(i)] = Rk[k]
        W[sh.outputs.index(o), sh.inputs.index(i)] = 1.0
    U, S, Vh = np.linalg.svd(M)
    c = U[:, 0] * S[0]
    b = Vh[0, :].copy()
    for _ in range(20):
        # c given b, then b given c, on the measured entries only
        den_c = (W * np.abs(b[None, :]) ** 2).sum(axis=1)
        c = np.where(den_c > 0, (W * M * np.conj(b[None, :])).sum(axis=1) / np.where(den_c > 0, den_c, 1), 0)
        den_b = (W * np.abs(c[:, None]) ** 2).sum(axis=0)
        b = np.where(den_b > 0, (W * M * np.conj(c[:, None])).sum(axis=0) / np.where(den_b > 0, den_b, 1), 0)
    g = int(np.argmax(np.abs(b)))
    if abs(b[g]) == 0:
        b[g] = 1.0
    scale = b[g]
    return c * scale, b / scale, g


def propose_unmodeled(
    sh: Shared, parts: Parts, n_peaks: int = 3, model_modes: list[tuple[float, float]] | None = None
) -> list[Effect]:
    """Unmodelled-mode guesses at the residual's strongest resonance-like peaks.

    ``model_modes`` lists the model's (omega_rad_s, zeta) so that a peak on one of
    them is not passed off as a mode the model lacks.
    """
    G = parts.response(sh.G0)
    R = sh.Gm - G
    wu, inv = np.unique(sh.omega_rad_s, return_inverse=True)
    power = np.bincount(inv, weights=np.abs(R / sh.sigma) ** 2, minlength=wu.size)
    count = np.bincount(inv, minlength=wu.size)
    excess = power / np.maximum(count, 1) - 1.0
    if wu.size >= 3:
        smooth = np.convolve(excess, np.ones(3) / 3.0, mode="same")
    else:
        smooth = excess
    peaks, _ = find_peaks(np.concatenate([[-np.inf], smooth, [-np.inf]]))
    peaks = peaks - 1
    peaks = peaks[(peaks >= 0) & (peaks < wu.size)]
    if peaks.size == 0:
        return []
    peaks = peaks[np.argsort(smooth[peaks])[::-1]][:n_peaks]
    out = []
    p, m = len(sh.outputs), len(sh.inputs)
    for pk in peaks:
        w0 = float(wu[pk])
        best: tuple[float, float, float, ComplexArray] | None = None
        for w in w0 * np.array([0.97, 0.985, 1.0, 1.015, 1.03]):
            for z in (0.003, 0.01, 0.03, 0.1, 0.3):
                b1, b2 = _mode_basis(sh, parts, pole(w, z))
                Rk, chi = _channel_residues(sh, R, b1, b2)
                if best is None or chi < best[0]:
                    best = (chi, float(w), z, Rk)
        assert best is not None
        _, w, z, Rk = best
        c, b, g = _rank_one(sh, Rk)
        others = [k for k in range(m) if k != g]
        theta = np.concatenate([[w, z], c.real, c.imag, b[others].real, b[others].imag])
        out.append(Effect("unmodeled_mode", {}, tuple(float(v) for v in theta),
                          {"p": p, "m": m, "gauge": g, "outputs": sh.outputs, "inputs": sh.inputs,
                           "model_modes": list(model_modes or [])}))
    return out


# ---------------------------------------------------------------------------------------
# modal decomposition and mode shifts


def modal_data(model: StateSpace, sh: Shared) -> dict[str, Any] | None:
    """Eigen-decomposition of the model restricted to the shared channels, once per diagnosis.

    Returns ``{"lam", "V", "W", "modes"}`` where ``modes`` lists the indices of the
    upper poles of the oscillatory modes sorted by natural frequency, or None when the
    eigenvector matrix is too ill-conditioned for residues to mean anything.
    """
    if "modal" in sh.extra:
        return sh.extra["modal"]  # type: ignore[no-any-return]
    lam, V = np.linalg.eig(model.A)
    cond = float(np.linalg.cond(V))
    if not np.isfinite(cond) or cond > 1e10:
        sh.extra["modal"] = None
        return None
    W = np.linalg.inv(V)
    oi = [model.output_index(o) for o in sh.outputs]
    ii = [model.input_index(i) for i in sh.inputs]
    left = model.C[oi, :] @ V
    right = W @ model.B[:, ii]
    upper = np.flatnonzero(lam.imag > 1e-9 * np.maximum(np.abs(lam), 1.0))
    order = upper[np.argsort(np.abs(lam[upper]))]
    # the engine's mode names (docs/modes.md): mode_index k is reported with the name of that mode
    named = modes.name_by_participation(model.A, model.B, {o: model.C[i] for i, o in enumerate(model.outputs)})
    names = []
    for i, k in enumerate(order):
        m = named.name_of(complex(lam[k]))
        names.append(m.name if m is not None else f"mode_{i + 1}")
    data = {"lam": lam, "V": V, "W": W, "left": left, "right": right, "modes": [int(k) for k in order],
            "omega_zeta": [(float(abs(lam[k])), float(-lam[k].real / abs(lam[k]))) for k in order], "names": names}
    sh.extra["modal"] = data
    return data


def mode_residue_points(sh: Shared, md: dict[str, Any], k: int) -> ComplexArray:
    """Residue of pole ``k`` at every flat point, in the measurement's units."""
    return sh.factor * md["left"][sh.out_idx, k] * md["right"][k, sh.in_idx]


class ModeShift(Kind):
    kind = "mode_shift"

    def components(self, eff: Effect, theta: FloatArray, sh: Shared) -> Components:
        Rpt = eff.data["Rpt"]
        lam0 = eff.data["lam"]
        new = pole(float(theta[0]), float(theta[1]))
        return Components(add=pair_term(Rpt, new, sh.s) - pair_term(Rpt, lam0, sh.s))

    def bounds(self, eff: Effect, sh: Shared) -> tuple[FloatArray, FloatArray]:
        w0 = eff.data["omega_model_rad_s"]
        return np.array([0.3 * w0, 1e-5]), np.array([3.0 * w0, 0.95])

    def parameters(self, eff: Effect, theta: FloatArray) -> dict[str, Any]:
        return {
            "mode_index": int(eff.target["mode_index"]), "mode": str(eff.data.get("mode_name", "")),
            "omega_rad_s": float(theta[0]), "zeta": float(theta[1]),
            "omega_model_rad_s": float(eff.data["omega_model_rad_s"]), "zeta_model": float(eff.data["zeta_model"]),
        }

    def plausibility(self, eff: Effect, sh: Shared) -> str | None:
        w, z = eff.theta
        w0 = eff.data["omega_model_rad_s"]
        if not 0.5 <= w / w0 <= 2.0:
            return f"moving the mode from {w0:.4g} to {w:.4g} rad/s is more than a factor 2: a different mode"
        if z > ZETA_MAX:
            return f"zeta = {z:.3g} is above {ZETA_MAX}"
        return None

    def evidence(self, eff: Effect, sh: Shared) -> str:
        w, z = eff.theta
        d = eff.data
        return (f"mode {eff.target['mode_index']} ({d.get('mode_name', '')}) of the model at "
                f"{d['omega_model_rad_s']:.4g} rad/s "
                f"(zeta {d['zeta_model']:.3g}) appears in the measurement at {w:.4g} rad/s (zeta {z:.3g}): "
                f"a {100 * (w / d['omega_model_rad_s'] - 1):+.3g} % frequency error (stiffness, mass, "
                "dimension or material)")


register(ModeShift())


def candidate_modes(sh: Shared, md: dict[str, Any], limit: int = 8) -> list[tuple[int, int]]:
    """(mode_index, pole index) of the model's modes visible in the measured band, most visible first.

    Visible: the mode's peak contribution ``|R| / |Re lambda|`` stands above three
    times the noise on some channel, and its frequency lies within the band widened by
    a factor 1.5 either side.
    """
    lam = md["lam"]
    lo, hi = float(sh.omega_rad_s.min()) / 1.5, float(sh.omega_rad_s.max()) * 1.5
    sig = float(np.median(sh.sigma))
    vis = []
    for mi, k in enumerate(md["modes"]):
        wn = abs(lam[k])
        if not lo <= wn <= hi:
            continue
        R = np.abs(sh.factor * md["left"][:, k][:, None] * md["right"][k, :][None, :])
        peak = float(R.max()) / max(abs(lam[k].real), 1e-9 * wn)
        if peak > 3.0 * sig:
            vis.append((peak / sig, mi, k))
    vis.sort(reverse=True)
    return [(mi, k) for _, mi, k in vis[:limit]]


def mode_shift_effect(sh: Shared, md: dict[str, Any], mode_index: int, k: int) -> Effect:
    lam = complex(md["lam"][k])
    wn = abs(lam)
    zeta = -lam.real / wn
    return Effect("mode_shift", {"mode_index": mode_index}, (wn, max(zeta, 1e-5)), {
        "lam": lam, "Rpt": mode_residue_points(sh, md, k), "omega_model_rad_s": wn, "zeta_model": zeta,
        "pole_index": k, "mode_name": mode_name(md, mode_index),
    })


def mode_name(md: dict[str, Any], mode_index: int) -> str:
    """The engine's name of mode ``mode_index`` (``tool``, ``pitching``, ``mode_<k>``; docs/modes.md)."""
    names = md.get("names") or []
    return str(names[mode_index]) if 0 <= mode_index < len(names) else f"mode_{mode_index + 1}"


def propose_mode_shift(
    sh: Shared, parts: Parts, md: dict[str, Any], mode_index: int, k: int, mask: np.ndarray | None = None
) -> Effect:
    """A mode shift's starting point from a scan of +/-25 % in frequency and x4 in damping
    (on the points in ``mask`` only, when given: one excitation level, say)."""
    eff = mode_shift_effect(sh, md, mode_index, k)
    m = np.ones(sh.n, dtype=bool) if mask is None else mask
    G = parts.response(sh.G0)[m]
    oi = (parts.out_mult * parts.in_mult)[m]
    Rpt = eff.data["Rpt"][m]
    s = sh.s[m]
    sig = sh.sigma[m]
    old = oi * pair_term(Rpt, eff.data["lam"], s)
    base = sh.Gm[m] - (G - old)
    w0, z0 = eff.theta
    best, best_chi = (w0, z0), np.inf
    for w in w0 * np.exp(np.linspace(-0.25, 0.25, 51)):
        for z in z0 * np.array([0.25, 0.5, 1.0, 2.0, 4.0]):
            z = float(np.clip(z, 1e-5, 0.9))
            r = (base - oi * pair_term(Rpt, pole(float(w), z), s)) / sig
            chi = float(np.sum(r.real**2 + r.imag**2))
            if chi < best_chi:
                best, best_chi = (float(w), z), chi
    return eff.with_theta(best)
