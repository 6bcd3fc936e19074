"""Physical parameter errors of a rig-built model: ``parameter_error`` {parameter, value}.

A mode shift says *that* a mode sits elsewhere; for a model built from a stored rig
(the FE chain of section 5.1 under PD control, eq. 5.9) the engineer wants to know
*which physical number* is off: a Young's modulus, a length, the actuator stiffness
k_s, the gains K_P and K_D. ``parameter_error`` moves one rig parameter and rebuilds
the model, so the explanation is physical, not a black box:

1. the starting value comes from the rig calibration (:func:`app.engine.structure.calibrate.calibrate`)
   against the natural frequencies the cheap mode-shift scans read off the residual;
2. the value is then refined on the chi-square of the whole response, each evaluation
   a rebuild of the rig (bounded Brent search on the log of the value);
3. its standard deviation comes from the curvature of the chi-square (Fisher
   information of the one parameter, ``var(log p) = 2 / (d^2 chi^2 / d (log p)^2)``).

Each rebuild of the 186-state seed rig costs about 0.13 s on one thread.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from scipy.optimize import minimize_scalar

from app.engine.core.errors import EngineError
from app.engine.core.fdata import FrequencyData
from app.engine.core.statespace import FloatArray, StateSpace
from app.engine.diagnose.base import Components, Effect, Kind, Parts, fit_effects, register
from app.engine.diagnose.modes import candidate_modes, modal_data, propose_mode_shift
from app.engine.diagnose.residual import Shared, chi_square, model_response_flat

#: A parameter moved by more than this factor either way is a different design, not an error.
FACTOR_LIMIT = 2.0
#: Relative agreement required between the rig's build and the model to be diagnosed.
BUILD_MATCH_RTOL = 1e-6


class ParameterError(Kind):
    kind = "parameter_error"
    refinable = False  # each evaluation is a rebuild: fitted by its own 1-D search

    def components(self, eff: Effect, theta: FloatArray, sh: Shared) -> Components:
        return Components(add=eff.data["add"])

    def parameters(self, eff: Effect, theta: FloatArray) -> dict[str, Any]:
        v0 = float(eff.data["initial_value"])
        v = float(theta[0])
        return {"parameter": eff.target["parameter"], "value": v, "initial_value": v0,
                "relative_change": v / v0 - 1.0}

    def confidence(self, eff: Effect) -> dict[str, dict[str, float]]:
        sd = eff.data.get("std")
        if sd is None or not np.isfinite(sd):
            return {}
        v = float(eff.theta[0])
        return {"value": {"std": float(sd), "ci95_low": v - 1.96 * sd, "ci95_high": v + 1.96 * sd}}

    def plausibility(self, eff: Effect, sh: Shared) -> str | None:
        r = float(eff.theta[0]) / float(eff.data["initial_value"])
        if not 1.0 / FACTOR_LIMIT < r < FACTOR_LIMIT:
            return (f"{eff.target['parameter']} would have to change by a factor {r:.3g}: a different design, "
                    "not a parameter error")
        return None

    def evidence(self, eff: Effect, sh: Shared) -> str:
        p = self.parameters(eff, np.asarray(eff.theta))
        return (f"rebuilding the rig with {p['parameter']} = {p['value']:.6g} (was {p['initial_value']:.6g}, "
                f"{100 * p['relative_change']:+.3g} %) moves its modes to where the measurement has them")


register(ParameterError())


def default_parameters(desc: Any) -> list[str]:
    """The rig's moduli, actuator stiffnesses and PD gains (the usual suspects)."""
    d = desc.to_dict()
    out = [f"materials.{name}.E_Pa" for name, m in d.get("materials", {}).items() if "E_Pa" in m]
    for k, a in enumerate(d.get("actuators", [])):
        for key in ("ks_N_per_m", "kp_N_per_m", "kd_Ns_per_m"):
            if isinstance(a.get(key), (int, float)) and not isinstance(a.get(key), bool) and a[key] > 0:
                out.append(f"actuators[{k}].{key}")
    return out


def proposer(
    rig: Any, model: StateSpace, fds: Sequence[FrequencyData], sh: Shared, parameters: Sequence[str] | None = None,
) -> Callable[[Shared, Parts, Sequence[Effect]], list[Effect]] | None:
    """A candidate generator for ``parameter_error``, or None when the model is not the rig's build.

    Parameters
    ----------
    rig
        The rig description (``app.engine.structure.rig.RigDescription``) the model was built from.
    parameters
        JSON paths of the parameters to try (default :func:`default_parameters`).
    """
    from app.engine.structure.calibrate import calibrate
    from app.engine.structure.rig import build_rig, get_parameter, with_parameters

    channels = list(sh.channels)
    built = build_rig(rig)
    g_built = sh.factor * model_response_flat(built.model, fds, channels)
    scale = float(np.max(np.abs(sh.G0)))
    if float(np.max(np.abs(g_built - sh.G0))) > BUILD_MATCH_RTOL * scale:
        sh.extra["parameter_error_note"] = "the model is not the rig's FE build; parameter_error was not tried"
        return None
    paths = list(parameters) if parameters is not None else default_parameters(rig)
    initial = {p: float(get_parameter(rig, p)) for p in paths}

    def rebuild(path: str) -> Callable[[float], StateSpace]:
        def f(value: float) -> StateSpace:
            return build_rig(with_parameters(rig, {path: float(value)})).model
        return f

    def response(path: str, value: float) -> np.ndarray:
        return sh.factor * model_response_flat(rebuild(path)(value), fds, channels)

    def propose(sh_: Shared, parts: Parts, accepted: Sequence[Effect]) -> list[Effect]:
        if any(e.kind == "parameter_error" for e in accepted):
            return []
        md = modal_data(model, sh_)
        targets = []
        if md is not None:
            for mi, k in candidate_modes(sh_, md, limit=4):
                # the measured frequency of each visible mode: a (cheap) fitted mode shift
                fit = fit_effects([propose_mode_shift(sh_, parts, md, mi, k)], list(accepted), sh_)
                targets.append({"mode": mi + 1, "value": float(fit.effects[0].theta[0])})
        # screen every parameter with one rebuild: the log-sensitivity of each visible
        # mode's frequency, the linear step that best moves them to the measured ones, and
        # the chi-square one rebuild there gives; only the two best go on to calibration
        lam0 = {int(tg["mode"]): complex(md["lam"][md["modes"][int(tg["mode"]) - 1]]) for tg in targets} if md else {}

        def chi_at(path: str, value: float) -> float:
            add = response(path, value) - sh_.G0
            return chi_square(sh_.Gm - parts.out_mult * (sh_.G0 + parts.add + add) * parts.in_mult, sh_.sigma)

        screened = []
        for path in paths:
            v0 = initial[path]
            step = 0.01
            try:
                poles = np.linalg.eigvals(rebuild(path)(v0 * np.exp(step)).A)
            except EngineError:
                continue
            S, tg = [], []
            for target in targets:
                lam = lam0[int(target["mode"])]
                moved = poles[np.argmin(np.abs(poles - lam))]
                S.append((np.log(abs(moved)) - np.log(abs(lam))) / step)
                tg.append(np.log(target["value"] / abs(lam)))
            Sa, ta = np.asarray(S), np.asarray(tg)
            delta = float(Sa @ ta / (Sa @ Sa)) if Sa.size and float(Sa @ Sa) > 1e-12 else 0.0
            delta = float(np.clip(delta, -np.log(FACTOR_LIMIT), np.log(FACTOR_LIMIT)))
            try:
                screened.append((chi_at(path, v0 * np.exp(delta)), path, v0 * np.exp(delta)))
            except EngineError:
                continue
        screened.sort()
        out = []
        for rank, (_chi, path, guess) in enumerate(screened):
            v0 = initial[path]
            if rank >= 2:
                # reported with the screen's value and score, not refined
                add = response(path, guess) - sh_.G0
                out.append(Effect("parameter_error", {"parameter": path}, (float(guess),), {
                    "add": add, "initial_value": v0, "std": None, "rebuild": rebuild(path), "screened_only": True,
                }))
                continue
            start = guess
            if targets:
                try:
                    cal = calibrate(rig, {"natural_frequencies_rad_s": targets},
                                    [{"path": path, "lower": v0 / FACTOR_LIMIT, "upper": v0 * FACTOR_LIMIT}],
                                    max_evaluations=20)
                    start = float(cal.parameters[0].value)
                except EngineError:
                    start = guess

            def chi(logv: float, path: str = path) -> float:
                return chi_at(path, float(np.exp(logv)))

            lo, hi = np.log(v0 / FACTOR_LIMIT), np.log(v0 * FACTOR_LIMIT)
            logv = float(np.clip(np.log(start), lo, hi))
            try:
                # a +/-1 % window around the calibrated start, moved while the optimum sits on its edge
                for _ in range(6):
                    a, b = max(lo, logv - 0.01), min(hi, logv + 0.01)
                    res = minimize_scalar(chi, bounds=(a, b), method="bounded", options={"xatol": 2e-5, "maxiter": 10})
                    logv = float(res.x)
                    if min(logv - a, b - logv) > 5e-4 or logv <= lo + 1e-9 or logv >= hi - 1e-9:
                        break
                h = 1e-3
                c0, cp, cm = chi(logv), chi(logv + h), chi(logv - h)
            except EngineError:
                continue
            curv = (cp - 2 * c0 + cm) / (h * h)
            v = float(np.exp(logv))
            sd = v * float(np.sqrt(2.0 / curv)) if curv > 0 else float("nan")
            add = response(path, v) - sh_.G0
            out.append(Effect("parameter_error", {"parameter": path}, (v,), {
                "add": add, "initial_value": v0, "std": sd, "rebuild": rebuild(path),
            }))
        return out

    return propose
