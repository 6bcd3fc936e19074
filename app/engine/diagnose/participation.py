"""``mode_participation``: one mode excited and seen in other proportions than the model says.

In the modal form of section 5.4.1 (eq. 5.11) every oscillatory mode contributes
``R_k / (s - lambda_k) + conj``, with the rank-one residue ``R_k = c_k b_k^T``: ``c_k = C v_k``
says how much each output sees the mode, ``b_k = w_k B`` how much each input excites it
(``v_k``, ``w_k`` its right and left eigenvectors). An actuator or a sensor placed elsewhere
than modelled, or a mode shape off (the FE model of eq. 5.14 against the measured system of
eq. 5.20), leaves the pole nearly where it is but scales these participation factors:

    R_k' = diag(beta) c_k b_k^T diag(alpha)

with one real ratio per output (``beta``) and per input (``alpha``). The product
``beta_o alpha_i`` is what the data determine, so one input ratio is fixed at 1 (the gauge:
the input with the largest participation); the pole may move with it (``omega_rad_s``,
``zeta``), so that a mode whose shape and frequency are both off is one effect.

The augmented model realises it exactly: the mode is removed from the outputs with its
spectral projector ``P_k = 2 Re(v_k w_k^T)`` (``C' = C (I - P_k)``, so that mode no longer
reaches any output) and appended as a two-state block with the new pole and residue.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from app.engine.core.statespace import FloatArray
from app.engine.diagnose.base import Components, Effect, Kind, Parts, register
from app.engine.diagnose.modes import (
    ZETA_MAX,
    mode_name,
    mode_residue_points,
    pair_term,
    pole,
    propose_mode_shift,
)
from app.engine.diagnose.residual import Shared

#: A participation ratio outside [1/RATIO_LIMIT, RATIO_LIMIT] is another mode, not a misplaced one.
RATIO_LIMIT = 5.0


def _ratios(eff: Effect, theta: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(beta per output, alpha per input) from theta = [omega, zeta, beta..., alpha (gauge left out)...]."""
    p, m, g = eff.data["p"], eff.data["m"], eff.data["gauge"]
    beta = np.asarray(theta[2 : 2 + p], dtype=np.float64)
    alpha = np.ones(m)
    others = [k for k in range(m) if k != g]
    alpha[others] = theta[2 + p : 2 + p + len(others)]
    return beta, alpha


class ModeParticipation(Kind):
    kind = "mode_participation"

    def components(self, eff: Effect, theta: FloatArray, sh: Shared) -> Components:
        beta, alpha = _ratios(eff, theta)
        Rpt = eff.data["Rpt"]
        new = pole(float(theta[0]), float(theta[1]))
        scaled = beta[sh.out_idx] * alpha[sh.in_idx] * Rpt
        return Components(add=pair_term(scaled, new, sh.s) - pair_term(Rpt, eff.data["lam"], sh.s))

    def bounds(self, eff: Effect, sh: Shared) -> tuple[FloatArray, FloatArray]:
        n = len(eff.theta)
        w0 = float(eff.data["omega_model_rad_s"])
        lo = np.full(n, 1.0 / (2 * RATIO_LIMIT))
        hi = np.full(n, 2 * RATIO_LIMIT)
        lo[0], hi[0] = 0.5 * w0, 2.0 * w0
        lo[1], hi[1] = 1e-5, 0.95
        return lo, hi

    def parameters(self, eff: Effect, theta: FloatArray) -> dict[str, Any]:
        beta, alpha = _ratios(eff, theta)
        return {
            "mode_index": int(eff.target["mode_index"]), "mode": str(eff.data.get("mode_name", "")),
            "omega_rad_s": float(theta[0]), "zeta": float(theta[1]),
            "omega_model_rad_s": float(eff.data["omega_model_rad_s"]), "zeta_model": float(eff.data["zeta_model"]),
            "input_participation": {i: float(a) for i, a in zip(eff.data["inputs"], alpha, strict=True)},
            "output_participation": {o: float(b) for o, b in zip(eff.data["outputs"], beta, strict=True)},
            "gauge_input": str(eff.data["inputs"][eff.data["gauge"]]),
        }

    def confidence_from_cov(self, eff: Effect, cov: FloatArray) -> dict[str, Any] | None:
        sd = np.sqrt(np.clip(np.diag(cov), 0.0, None))
        th = np.asarray(eff.theta, dtype=np.float64)
        p, g = eff.data["p"], eff.data["gauge"]

        def spread(k: int) -> dict[str, float]:
            return {"std": float(sd[k]), "ci95_low": float(th[k] - 1.96 * sd[k]), "ci95_high": float(th[k] + 1.96 * sd[k])}

        others = [k for k in range(eff.data["m"]) if k != g]
        return {
            "omega_rad_s": spread(0), "zeta": spread(1),
            "output_participation": [{o: spread(2 + k)} for k, o in enumerate(eff.data["outputs"])],
            "input_participation": [{eff.data["inputs"][i]: spread(2 + p + k)} for k, i in enumerate(others)],
        }

    def plausibility(self, eff: Effect, sh: Shared) -> str | None:
        beta, alpha = _ratios(eff, np.asarray(eff.theta))
        z = float(eff.theta[1])
        if z > ZETA_MAX:
            return f"zeta = {z:.3g} is above {ZETA_MAX}"
        w, w0 = float(eff.theta[0]), float(eff.data["omega_model_rad_s"])
        if not 0.7 <= w / w0 <= 1.4:
            return f"moving the mode from {w0:.4g} to {w:.4g} rad/s: a different mode, not its participation"
        r = np.concatenate([beta, alpha])
        if np.any(r < 1.0 / RATIO_LIMIT) or np.any(r > RATIO_LIMIT):
            return (f"a participation ratio of {float(r[np.argmax(np.abs(np.log(r)))]):.3g} is outside "
                    f"[1/{RATIO_LIMIT:g}, {RATIO_LIMIT:g}]: another mode, not this one misplaced")
        return None

    def evidence(self, eff: Effect, sh: Shared) -> str:
        p = self.parameters(eff, np.asarray(eff.theta))
        ins = ", ".join(f"{k} x{v:.3g}" for k, v in p["input_participation"].items())
        outs = ", ".join(f"{k} x{v:.3g}" for k, v in p["output_participation"].items())
        return (f"mode {p['mode_index']} ({p['mode']}) of the model at {p['omega_model_rad_s']:.4g} rad/s is excited "
                f"and seen in other proportions (inputs {ins}; outputs {outs}; relative to {p['gauge_input']}) "
                f"at {p['omega_rad_s']:.4g} rad/s: the actuator or sensor location, or the mode shape, differs")


register(ModeParticipation())


def propose_participation(sh: Shared, parts: Parts, md: dict[str, Any], mode_index: int, k: int) -> Effect:
    """A participation candidate for mode ``mode_index``: the pole from the mode-shift scan, every
    ratio 1 (the model's participation), the gauge on the input that excites the mode most."""
    start = propose_mode_shift(sh, parts, md, mode_index, k)
    lam = complex(md["lam"][k])
    wn = abs(lam)
    p, m = len(sh.outputs), len(sh.inputs)
    g = int(np.argmax(np.abs(md["right"][k, :])))
    theta = (float(start.theta[0]), float(start.theta[1])) + (1.0,) * (p + m - 1)
    return Effect("mode_participation", {"mode_index": mode_index}, theta, {
        "lam": lam, "Rpt": mode_residue_points(sh, md, k), "omega_model_rad_s": wn, "zeta_model": -lam.real / wn,
        "pole_index": k, "mode_name": mode_name(md, mode_index), "p": p, "m": m, "gauge": g,
        "outputs": tuple(sh.outputs), "inputs": tuple(sh.inputs),
    })


def realise(A: np.ndarray, B: np.ndarray, C: np.ndarray, outputs: tuple[str, ...] | list[str],
            inputs: tuple[str, ...] | list[str], eff: Effect) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The exact state-space change of one participation effect (see the module docstring): ``C`` with
    the mode projected out, and the appended two-state block's rows of ``A``, ``B`` and columns of ``C``."""
    lam, V = np.linalg.eig(A)
    W = np.linalg.inv(V)
    k = int(np.argmin(np.abs(lam - eff.data["lam"])))
    P = 2.0 * np.real(np.outer(V[:, k], W[k, :]))
    c_k = C @ V[:, k]
    b_k = W[k, :] @ B
    beta, alpha = _ratios(eff, np.asarray(eff.theta, dtype=np.float64))
    bo = {o: b for o, b in zip(eff.data["outputs"], beta, strict=True)}
    ai = {i: a for i, a in zip(eff.data["inputs"], alpha, strict=True)}
    cm = c_k * np.array([bo.get(o, 1.0) for o in outputs])
    bm = b_k * np.array([ai.get(i, 1.0) for i in inputs])
    lam_m = pole(float(eff.theta[0]), float(eff.theta[1]))
    Am = np.array([[lam_m.real, -lam_m.imag], [lam_m.imag, lam_m.real]])
    Bm = np.vstack([bm.real, bm.imag])
    Cm = np.column_stack([2.0 * cm.real, -2.0 * cm.imag])
    return C - C @ P, Am, Bm, Cm
