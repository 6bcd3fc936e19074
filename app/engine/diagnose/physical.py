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
#: Relative finite-difference step of a parameter whose every evaluation is a rebuild.
REBUILD_DIFF_STEP = 1e-5
#: Relative agreement required between the rig's build and the model to be diagnosed.
BUILD_MATCH_RTOL = 1e-6


class ParameterError(Kind):
    kind = "parameter_error"
    refinable = False  # each evaluation is a rebuild: not moved while candidates are screened
    #: ... but refined with every accepted effect after each acceptance (issue 13).
    jointly_refinable = True

    def components(self, eff: Effect, theta: FloatArray, sh: Shared) -> Components:
        add_at = eff.data.get("add_at")
        if add_at is not None and float(theta[0]) != float(eff.theta[0]):
            return Components(add=add_at(float(theta[0])))
        return Components(add=eff.data["add"])

    def diff_step(self, eff: Effect) -> float:
        # a rebuilt rig's response carries ~1e-7 relative numerical noise (assembly, eigenvectors):
        # a 1e-5 relative step keeps the derivative, and so the parameter's interval, to ~1 %
        return REBUILD_DIFF_STEP

    def bounds(self, eff: Effect, sh: Shared) -> tuple[FloatArray, FloatArray]:
        v0 = float(eff.data["initial_value"])
        return np.array([v0 / FACTOR_LIMIT]), np.array([v0 * FACTOR_LIMIT])

    def parameters(self, eff: Effect, theta: FloatArray) -> dict[str, Any]:
        v0 = float(eff.data["initial_value"])
        v = float(theta[0])
        return {"parameter": eff.target["parameter"], "value": v, "initial_value": v0,
                "relative_change": v / v0 - 1.0}

    def confidence(self, eff: Effect) -> dict[str, dict[str, float]] | None:
        if eff.data.get("jointly_refined"):
            return None  # the joint fit's covariance (with its correlations to the other effects)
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


def refit_parameter_error(eff: Effect) -> Effect:
    """The effect with its stored ``add`` at its current value (after a joint fit moved it)."""
    add_at = eff.data.get("add_at")
    if add_at is None:
        return eff
    return Effect(eff.kind, eff.target, eff.theta, {**eff.data, "add": add_at(float(eff.theta[0])),
                                                     "jointly_refined": True})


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
    from app.engine.structure.rig import build_rig, get_parameter

    channels = list(sh.channels)
    built = build_rig(rig)
    g_built = sh.factor * model_response_flat(built.model, fds, channels)
    scale = float(np.max(np.abs(sh.G0)))
    if float(np.max(np.abs(g_built - sh.G0))) > BUILD_MATCH_RTOL * scale:
        sh.extra["parameter_error_note"] = "the model is not the rig's FE build; parameter_error was not tried"
        return None
    paths = list(parameters) if parameters is not None else default_parameters(rig)
    initial = {p: float(get_parameter(rig, p)) for p in paths}
    return _ParameterProposer(rig, model, fds, channels, paths, initial, sh.factor)


class _ParameterProposer:
    """Proposes ``parameter_error`` candidates: every parameter screened with one rebuild, the two
    best calibrated to the measured mode frequencies and refined on the chi-square."""

    def __init__(self, rig: Any, model: StateSpace, fds: Sequence[FrequencyData], channels: list[tuple[str, str]],
                 paths: list[str], initial: dict[str, float], factor: Any) -> None:
        self.rig, self.model, self.fds, self.channels = rig, model, fds, channels
        self.paths, self.initial, self.factor = paths, initial, factor

    def rebuild(self, path: str) -> Callable[[float], StateSpace]:
        from app.engine.structure.rig import build_rig, with_parameters

        def f(value: float) -> StateSpace:
            return build_rig(with_parameters(self.rig, {path: float(value)})).model
        return f

    def response(self, path: str, value: float) -> np.ndarray:
        return self.factor * model_response_flat(self.rebuild(path)(value), self.fds, self.channels)

    def add_at(self, path: str, sh_: Shared) -> Callable[[float], np.ndarray]:
        """The additive response change of the rig rebuilt at a value of ``path`` (cached: the joint
        refinement asks for the same value once per parameter of its finite-difference Jacobian)."""
        cache: dict[float, np.ndarray] = {}

        def f(value: float) -> np.ndarray:
            key = float(value)
            if key not in cache:
                if len(cache) > 32:
                    cache.clear()
                cache[key] = self.response(path, key) - sh_.G0
            return cache[key]
        return f

    def __call__(self, sh_: Shared, parts: Parts, accepted: Sequence[Effect]) -> list[Effect]:
        if any(e.kind == "parameter_error" for e in accepted):
            return []
        md = modal_data(self.model, sh_)
        targets = []
        if md is not None:
            for mi, k in candidate_modes(sh_, md, limit=4):
                # the measured frequency of each visible mode: a (cheap) fitted mode shift
                fit = fit_effects([propose_mode_shift(sh_, parts, md, mi, k)], list(accepted), sh_)
                targets.append({"mode": mi + 1, "value": float(fit.effects[0].theta[0])})
        lam0 = {int(tg["mode"]): complex(md["lam"][md["modes"][int(tg["mode"]) - 1]]) for tg in targets} if md else {}

        def chi_at(path: str, value: float) -> float:
            add = self.response(path, value) - sh_.G0
            return chi_square(sh_.Gm - parts.out_mult * (sh_.G0 + parts.add + add) * parts.in_mult, sh_.sigma)

        out = []
        for rank, (_chi, path, guess) in enumerate(self._screen(targets, lam0, chi_at)):
            v0 = self.initial[path]
            if rank >= 2:
                # reported with the screen's value and score, not refined
                add_at = self.add_at(path, sh_)
                out.append(Effect("parameter_error", {"parameter": path}, (float(guess),), {
                    "add": add_at(float(guess)), "initial_value": v0, "std": None, "rebuild": self.rebuild(path),
                    "screened_only": True, "add_at": add_at,
                }))
                continue
            refined = self._refine(path, self._calibrated_start(path, guess, targets), chi_at)
            if refined is None:
                continue
            v, sd = refined
            add_at = self.add_at(path, sh_)
            out.append(Effect("parameter_error", {"parameter": path}, (v,), {
                "add": add_at(v), "initial_value": v0, "std": sd, "rebuild": self.rebuild(path), "add_at": add_at,
            }))
        return out

    def _screen(self, targets: list[dict[str, Any]], lam0: dict[int, complex],
                chi_at: Callable[[str, float], float]) -> list[tuple[float, str, float]]:
        """Every parameter with one rebuild: the log-sensitivity of each visible mode's frequency, the
        linear step that best moves them to the measured ones, and the chi-square there; best first."""
        screened = []
        for path in self.paths:
            v0 = self.initial[path]
            step = 0.01
            try:
                poles = np.linalg.eigvals(self.rebuild(path)(v0 * np.exp(step)).A)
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
        return screened

    def _calibrated_start(self, path: str, guess: float, targets: list[dict[str, Any]]) -> float:
        """The parameter calibrated to the measured mode frequencies (the screen's guess if that fails)."""
        from app.engine.structure.calibrate import calibrate

        if not targets:
            return guess
        v0 = self.initial[path]
        try:
            cal = calibrate(self.rig, {"natural_frequencies_rad_s": targets},
                            [{"path": path, "lower": v0 / FACTOR_LIMIT, "upper": v0 * FACTOR_LIMIT}],
                            max_evaluations=20)
            return float(cal.parameters[0].value)
        except EngineError:
            return guess

    def _refine(self, path: str, start: float, chi_at: Callable[[str, float], float]) -> tuple[float, float] | None:
        """The chi-square minimum near ``start`` and its std from the curvature (NaN when not convex);
        None when a trial rig is invalid."""
        v0 = self.initial[path]

        def chi(logv: float) -> float:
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
            return None
        curv = (cp - 2 * c0 + cm) / (h * h)
        v = float(np.exp(logv))
        return v, v * float(np.sqrt(2.0 / curv)) if curv > 0 else float("nan")
