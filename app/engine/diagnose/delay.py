"""Time delays: on all channels or on one input (issue 6, ``time_delay``).

A pure delay multiplies the response by ``exp(-j omega tau)``: the ratio
``G_meas / G_model`` then has unit magnitude and a phase falling linearly with
frequency. The initial guess is that slope (weighted by the signal-to-noise ratio),
checked against a coarse scan of tau so that a wrapped phase cannot mislead it.
For state-space use :mod:`.augment` realises the delay as a Pade approximant of stated
order and keeps the exact delay for frequency-domain analyses.
"""

from __future__ import annotations

import numpy as np

from app.engine.core.statespace import FloatArray
from app.engine.diagnose.base import Components, Effect, Kind, Parts, register
from app.engine.diagnose.residual import Shared

#: Largest delay considered, s (a rig's converters and filters add well under this).
TAU_MAX_S = 0.05


def _mask(eff: Effect, sh: Shared) -> np.ndarray:
    if "input" in eff.target:
        return sh.in_idx == sh.inputs.index(eff.target["input"])
    return np.ones(sh.n, dtype=bool)


class TimeDelay(Kind):
    kind = "time_delay"

    def components(self, eff: Effect, theta: FloatArray, sh: Shared) -> Components:
        f = np.exp(-sh.s * theta[0])
        if "input" in eff.target:
            f = np.where(_mask(eff, sh), f, 1.0 + 0j)
        return Components(in_mult=f)

    def bounds(self, eff: Effect, sh: Shared) -> tuple[FloatArray, FloatArray]:
        return np.array([-TAU_MAX_S]), np.array([TAU_MAX_S])

    def parameters(self, eff: Effect, theta: FloatArray) -> dict[str, float]:
        return {"tau_s": float(theta[0]), "input": eff.target.get("input", "all")}  # type: ignore[dict-item]

    def plausibility(self, eff: Effect, sh: Shared) -> str | None:
        tau = eff.theta[0]
        if tau <= 0:
            return f"tau = {tau:.3g} s is not causal (the measurement would lead the model)"
        if tau >= 0.999 * TAU_MAX_S:
            return f"tau = {tau:.3g} s is at the search limit {TAU_MAX_S} s"
        return None

    def evidence(self, eff: Effect, sh: Shared) -> str:
        where = f"input {eff.target['input']}'s column" if "input" in eff.target else "every channel"
        return (f"the phase of G_meas / G_model on {where} falls linearly with frequency: "
                f"a delay of {eff.theta[0] * 1e3:.4g} ms")


register(TimeDelay())


def propose_delays(sh: Shared, parts: Parts, targets: list[dict[str, str]]) -> list[Effect]:
    """Initial delay guesses, one per target (``{}`` for all channels, ``{"input": u}``)."""
    G = parts.response(sh.G0)
    out = []
    for target in targets:
        eff = Effect("time_delay", dict(target), (0.0,))
        m = _mask(eff, sh)
        guess = _phase_slope(sh, G, m)
        # a coarse scan on the subset of points guards against a mis-unwrapped phase
        w = sh.omega_rad_s[m]
        # scan +/- 5 turns of phase at the top frequency in eighth-turn steps
        wtop = max(float(w.max()), 1e-9) if w.size else 1.0
        span = min(TAU_MAX_S, 10.0 * np.pi / wtop)
        taus = np.arange(-span, span + 1e-15, np.pi / (4.0 * wtop))
        # chi-square(tau) = const - 2 Re sum conj(G_meas) G exp(-j omega tau) / sigma^2: the scan is one
        # matrix-vector product of a non-uniform Fourier sum
        sub_gm, sub_g, sub_sig = sh.Gm[m], G[m], sh.sigma[m]
        c = np.conj(sub_gm) * sub_g / sub_sig**2
        taus = np.concatenate([[guess], taus])
        cross = np.empty(taus.size)
        for start in range(0, taus.size, 128):
            blk = taus[start : start + 128]
            cross[start : start + blk.size] = (np.exp(-1j * np.outer(blk, w)) @ c).real
        best = float(taus[int(np.argmax(cross))])
        out.append(eff.with_theta([float(np.clip(best, -TAU_MAX_S, TAU_MAX_S))]))
    return out


def _phase_slope(sh: Shared, G: np.ndarray, mask: np.ndarray) -> float:
    """Weighted slope of the unwrapped phase of G_meas / G through the origin, per channel run."""
    num = 0.0
    den = 0.0
    for a, b in sh.segments:
        m = mask[a:b]
        if not np.any(m):
            continue
        g = G[a:b][m]
        gm = sh.Gm[a:b][m]
        sig = sh.sigma[a:b][m]
        w = sh.omega_rad_s[a:b][m]
        snr = np.abs(g) / sig
        ok = snr > 3.0
        if np.count_nonzero(ok) < 3:
            continue
        ph = np.unwrap(np.angle(gm[ok] / g[ok]))
        # anchor the unwrapped phase near zero at the lowest frequency used
        ph -= 2 * np.pi * np.round(ph[0] / (2 * np.pi))
        wt = snr[ok] ** 2
        num += float(np.sum(wt * w[ok] * ph))
        den += float(np.sum(wt * w[ok] ** 2))
    return -num / den if den > 0 else 0.0
