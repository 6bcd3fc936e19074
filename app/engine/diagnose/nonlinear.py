"""Level dependence: a mode whose frequency or damping moves with the excitation level.

The seed's first suspect for the errors of Figure 5.12 is that "the dynamics of FE
model is a linear model which cannot account for some nonlinear effects on the test
rig" (end of section 5.4). A linear effect is the same at every excitation level; a
nonlinear one is not. When the measurement holds the same channels at several levels,
``nonlinearity`` fits one mode's pole separately at every level (a ``mode_shift``
per level, 2 L parameters) and is accepted only when that beats the common, linear
shift of the same mode by a likelihood-ratio test on the 2 (L - 1) extra parameters:
then the level dependence is reported with the per-level parameters and its trend
instead of being forced into one linear effect.

A level-dependent mode has no linear state-space realisation; the augmented model
leaves it out (see docs/diagnosis.md).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from app.engine.core.statespace import FloatArray
from app.engine.diagnose.base import Components, Effect, Kind, Parts, register
from app.engine.diagnose.modes import (
    ZETA_MAX,
    mode_shift_effect,
    pair_term,
    pole,
    propose_mode_shift,
)
from app.engine.diagnose.residual import Shared


class Nonlinearity(Kind):
    kind = "nonlinearity"

    def components(self, eff: Effect, theta: FloatArray, sh: Shared) -> Components:
        Rpt = eff.data["Rpt"]
        lam0 = eff.data["lam"]
        add = -pair_term(Rpt, lam0, sh.s)
        L = len(sh.levels)
        for lev in range(L):
            m = sh.level_idx == lev
            new = pole(float(theta[2 * lev]), float(theta[2 * lev + 1]))
            add = add + np.where(m, pair_term(Rpt, new, sh.s), 0.0)
        return Components(add=add)

    def bounds(self, eff: Effect, sh: Shared) -> tuple[FloatArray, FloatArray]:
        w0 = eff.data["omega_model_rad_s"]
        L = len(sh.levels)
        return np.tile([0.3 * w0, 1e-5], L), np.tile([3.0 * w0, 0.95], L)

    def parameters(self, eff: Effect, theta: FloatArray) -> dict[str, Any]:
        levels = eff.data["levels"]
        w = np.asarray(theta[0::2], dtype=np.float64)
        z = np.asarray(theta[1::2], dtype=np.float64)
        lv = np.asarray(levels, dtype=np.float64)
        quantity, slope = _trend(lv, w, z)
        trend = "increasing" if slope > 0 else "decreasing"
        per_level = [
            {"excitation_level": float(lv[k]), "omega_rad_s": float(w[k]), "zeta": float(z[k])}
            for k in range(lv.size)
        ]
        return {
            "mode_index": int(eff.target["mode_index"]), "mode": str(eff.data.get("mode_name", "")),
            "quantity": quantity, "trend": trend,
            "slope_per_unit_level": float(slope), "omega_model_rad_s": float(eff.data["omega_model_rad_s"]),
            "per_level": per_level,
        }

    def confidence_from_cov(self, eff: Effect, cov: FloatArray) -> dict[str, Any] | None:
        """Per-level standard deviations and that of the trend's slope (linear in the per-level values)."""
        L = len(eff.data["levels"])
        if cov.shape != (2 * L, 2 * L):
            return None
        sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
        per = [{"omega_rad_s": {"std": float(sd[2 * k])}, "zeta": {"std": float(sd[2 * k + 1])}} for k in range(L)]
        p = self.parameters(eff, np.asarray(eff.theta))
        lv = np.asarray(eff.data["levels"], dtype=np.float64)
        out: dict[str, Any] = {"per_level": per}
        if lv.size > 1 and np.ptp(lv) > 0:
            x = lv - lv.mean()
            a = x / np.sum(x * x)
            idx = np.arange(L) * 2 + (1 if p["quantity"] == "zeta" else 0)
            s_slope = float(np.sqrt(max(a @ cov[np.ix_(idx, idx)] @ a, 0.0)))
            v = float(p["slope_per_unit_level"])
            out["slope_per_unit_level"] = {"std": s_slope, "ci95_low": v - 1.96 * s_slope, "ci95_high": v + 1.96 * s_slope}
        return out

    def plausibility(self, eff: Effect, sh: Shared) -> str | None:
        w0 = eff.data["omega_model_rad_s"]
        w = np.asarray(eff.theta[0::2])
        z = np.asarray(eff.theta[1::2])
        if np.any(w / w0 < 0.5) or np.any(w / w0 > 2.0):
            return "a level moves the mode by more than a factor 2"
        if np.any(z > ZETA_MAX):
            return f"a level's damping exceeds {ZETA_MAX}"
        return None

    def evidence(self, eff: Effect, sh: Shared) -> str:
        p = self.parameters(eff, np.asarray(eff.theta))
        lv = [d["excitation_level"] for d in p["per_level"]]
        vals = [d[p["quantity"]] for d in p["per_level"]]
        pairs = ", ".join(f"{v:.4g} at level {lvl:g}" for lvl, v in zip(lv, vals, strict=True))
        return (f"mode {p['mode_index']} ({p['mode']}, {p['omega_model_rad_s']:.4g} rad/s in the model) changes with the "
                f"excitation level: {p['quantity']} {pairs} ({p['trend']}); a linear effect cannot explain "
                "this, the rig behaves nonlinearly")


register(Nonlinearity())


def _trend(lv: FloatArray, w: FloatArray, z: FloatArray) -> tuple[str, float]:
    """Which quantity moves more with level (relative least-squares slope), and its slope."""
    if lv.size < 2 or np.ptp(lv) == 0:
        return "omega_rad_s", 0.0
    x = lv - lv.mean()
    sw = float(np.sum(x * (w - w.mean())) / np.sum(x * x))
    sz = float(np.sum(x * (z - z.mean())) / np.sum(x * x))
    rel_w = abs(sw) * np.ptp(lv) / max(float(np.mean(w)), 1e-300)
    rel_z = abs(sz) * np.ptp(lv) / max(float(np.mean(z)), 1e-300)
    # a damping ratio is estimated far less precisely than a frequency; the frequency
    # wins unless the damping moves ten times more in relative terms
    if rel_z > 10.0 * rel_w:
        return "zeta", sz
    return "omega_rad_s", sw


def propose_nonlinearity(sh: Shared, parts: Parts, md: dict[str, Any], mode_index: int, k: int) -> Effect:
    """Per-level mode shifts of one model mode, each level's start from its own scan."""
    base = mode_shift_effect(sh, md, mode_index, k)
    L = len(sh.levels)
    theta = np.concatenate([
        np.asarray(propose_mode_shift(sh, parts, md, mode_index, k, sh.level_idx == lev).theta)
        for lev in range(L)
    ])
    data = dict(base.data)
    data["levels"] = [float(v) if v is not None else float(k) for k, v in enumerate(sh.levels)]
    return Effect("nonlinearity", dict(base.target), tuple(float(v) for v in theta), data)
