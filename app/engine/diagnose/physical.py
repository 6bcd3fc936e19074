"""Physical parameter errors of a rig-built model: ``parameter_error`` {parameter, value}.

A mode shift says *that* a mode sits elsewhere; for a model built from a stored rig
(the FE chain of section 5.1 under PD control, eq. 5.9) the engineer wants to know
*which physical numbers* are off: a Young's modulus, a length, the actuator stiffness
k_s, the gains K_P and K_D. ``parameter_error`` moves rig parameters and rebuilds the
model, so the explanation is physical, not a black box. One effect is one parameter;
several can be accepted, together (a *group* candidate, fitted jointly) or in later rounds:

1. every parameter is screened with one rebuild: its log-sensitivity (the response and the
   visible modes' frequencies per unit change of ``log p``), the linear step that best moves
   the modes to the measured frequencies (read off the residual by cheap mode-shift fits),
   and the chi-square there;
2. identifiability from the same sensitivities, weighted by the noise and by the accepted
   effects' input and output factors: a parameter whose sensitivity lies in the span of a
   better one's (multiple correlation beyond
   :data:`app.engine.structure.calibrate.CONFOUNDED_CORRELATION`, e.g. K_P and k_s, which
   enter the loop only as K_P - k_s) is *confounded* with it: it is not moved, and the moved
   one reports it, with the combination the data determine (``K_P - k_s``);
3. the best two are calibrated to the measured mode frequencies
   (:func:`app.engine.structure.calibrate.calibrate`) and refined on the chi-square of the
   whole response (Gauss-Newton on ``log p`` with step halving, one rebuild per parameter and
   iteration; the std from the Fisher information ``J^T J``);
4. the *group*: the best one plus every further separable parameter whose joint fit
   (Gauss-Newton on ``log p``, one rebuild per parameter and iteration) improves the
   chi-square significantly, proposed as one candidate with one parameter per member.

Several parameter errors do not add: the rig rebuilt with two changes is not the sum of the
two single changes. The accepted ones are therefore *telescoped*: in acceptance order, the
response change of member j is ``R(p_1..p_j) - R(p_1..p_{j-1})``, so that their sum is the
rig rebuilt with all of them (:func:`settle_parameter_errors`), and the joint refinement
linearises all of them at once about the current values (:func:`linearise_parameter_errors`,
one rebuild per parameter).

Each rebuild of the 186-state seed rig costs about 0.13 s on one thread.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from typing import Any

import numpy as np
from scipy import stats

from app.engine.core.errors import EngineError
from app.engine.core.fdata import FrequencyData
from app.engine.core.statespace import ComplexArray, FloatArray, StateSpace
from app.engine.diagnose.base import Components, Effect, Kind, Parts, fit_effects, register
from app.engine.diagnose.modes import candidate_modes, modal_data, propose_mode_shift
from app.engine.diagnose.residual import Shared, model_response_flat

#: A parameter moved by more than this factor either way is a different design, not an error.
FACTOR_LIMIT = 2.0
#: Relative finite-difference step of a parameter whose every evaluation is a rebuild.
REBUILD_DIFF_STEP = 1e-5
#: Relative agreement required between the rig's build and the model to be diagnosed.
BUILD_MATCH_RTOL = 1e-6
#: Step in log p of the screening sensitivities and of the joint linearisation (a rebuild
#: carries ~1e-7 relative numerical noise: the derivative keeps ~1e-3 relative accuracy).
SENSITIVITY_STEP = 1e-4
#: Most members of a group candidate (each one rebuild per Gauss-Newton iteration).
MAX_GROUP = 4
#: Significance of one more member of a group (likelihood ratio on one parameter, before
#: Bonferroni over the parameters tried; the search then tests the group as a whole).
ALPHA_MEMBER = 0.01


class ParameterError(Kind):
    kind = "parameter_error"
    refinable = False  # each evaluation is a rebuild: not moved while candidates are screened
    #: ... but refined with every accepted effect after each acceptance (issue 13).
    jointly_refinable = True

    def components(self, eff: Effect, theta: FloatArray, sh: Shared) -> Components:
        add_at = eff.data.get("add_at")
        if add_at is not None and len(theta) == 1 and float(theta[0]) != float(eff.theta[0]):
            return Components(add=add_at(float(theta[0])))
        return Components(add=eff.data["add"])

    def diff_step(self, eff: Effect) -> float:
        # a rebuilt rig's response carries ~1e-7 relative numerical noise (assembly, eigenvectors):
        # a 1e-5 relative step keeps the derivative, and so the parameter's interval, to ~1 %
        return REBUILD_DIFF_STEP

    def bounds(self, eff: Effect, sh: Shared) -> tuple[FloatArray, FloatArray]:
        v0 = np.array([float(m.data["initial_value"]) for m in _members(eff)])
        return v0 / FACTOR_LIMIT, v0 * FACTOR_LIMIT

    def parameters(self, eff: Effect, theta: FloatArray) -> dict[str, Any]:
        if "members" in eff.data:
            rows = [self.parameters(m, np.asarray(m.theta)) for m in eff.data["members"]]
            return {"parameter": " + ".join(str(r["parameter"]) for r in rows),
                    "members": [{k: r[k] for k in ("parameter", "value", "initial_value", "relative_change")}
                                for r in rows]}
        v0 = float(eff.data["initial_value"])
        v = float(theta[0])
        out: dict[str, Any] = {"parameter": eff.target["parameter"], "value": v, "initial_value": v0,
                               "relative_change": v / v0 - 1.0}
        conf = eff.data.get("confounded") or []
        if conf:
            # only a combination is determined: the value holds with the others at their model values
            out["unique"] = False
            out["confounded_with"] = [{"parameter": q, "correlation": c, "coefficient": a} for q, c, a, _ in conf]
            out["combination"] = eff.target["parameter"] + "".join(f" {a:+.6g} * {q}" for q, _, a, _ in conf)
            out["combination_value"] = v + sum(a * q0 for _, _, a, q0 in conf)
            out["combination_initial_value"] = v0 + sum(a * q0 for _, _, a, q0 in conf)
        return out

    def confidence(self, eff: Effect) -> dict[str, dict[str, float]] | None:
        if eff.data.get("jointly_refined") or "members" in eff.data:
            return None  # the joint fit's covariance (with its correlations to the other effects)
        sd = eff.data.get("std")
        if sd is None or not np.isfinite(sd):
            return {}
        v = float(eff.theta[0])
        v0 = float(eff.data["initial_value"])
        out = {"value": {"std": float(sd), "ci95_low": v - 1.96 * sd, "ci95_high": v + 1.96 * sd},
               "relative_change": {"std": float(sd) / v0, "ci95_low": (v - 1.96 * sd) / v0 - 1.0,
                                   "ci95_high": (v + 1.96 * sd) / v0 - 1.0}}
        if eff.data.get("confounded"):
            c = self.parameters(eff, np.asarray(eff.theta))["combination_value"]  # d combination / d value = 1
            out["combination_value"] = {"std": float(sd), "ci95_low": c - 1.96 * sd, "ci95_high": c + 1.96 * sd}
        return out

    def plausibility(self, eff: Effect, sh: Shared) -> str | None:
        for m in _members(eff):
            r = float(m.theta[0]) / float(m.data["initial_value"])
            if not 1.0 / FACTOR_LIMIT < r < FACTOR_LIMIT:
                return (f"{m.target['parameter']} would have to change by a factor {r:.3g}: a different design, "
                        "not a parameter error")
        return None

    def evidence(self, eff: Effect, sh: Shared) -> str:
        p = self.parameters(eff, np.asarray(eff.theta))
        text = (f"rebuilding the rig with {p['parameter']} = {p['value']:.6g} (was {p['initial_value']:.6g}, "
                f"{100 * p['relative_change']:+.3g} %) moves its modes to where the measurement has them")
        if eff.data.get("fitted_with"):
            text += " (fitted jointly with " + ", ".join(eff.data["fitted_with"]) + ")"
        if p.get("confounded_with"):
            text += (f"; confounded with {', '.join(c['parameter'] for c in p['confounded_with'])}: the data "
                     f"determine only {p['combination']} = {p['combination_value']:.6g} (was "
                     f"{p['combination_initial_value']:.6g}); the value shown holds with the others at their "
                     "model values")
        return text


def _members(eff: Effect) -> list[Effect]:
    return list(eff.data["members"]) if "members" in eff.data else [eff]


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


class RigResponses:
    """The rig's response at the flat points (measurement units) rebuilt with parameter values.

    ``response({})`` is the diagnosed model's own response ``G0`` (the build was checked to
    reproduce it), so telescoped changes sum to the rebuild minus ``G0`` exactly.
    """

    def __init__(self, rig: Any, fds: Sequence[FrequencyData], channels: list[tuple[str, str]], factor: float,
                 G0: ComplexArray, initial: dict[str, float]) -> None:
        self.rig, self.fds, self.channels, self.factor, self.G0 = rig, fds, channels, factor, G0
        self.initial = initial
        self._cache: dict[tuple[tuple[str, float], ...], tuple[StateSpace, ComplexArray]] = {}

    def _key(self, values: Mapping[str, float]) -> tuple[tuple[str, float], ...]:
        # a parameter at its model value is no change (keeps the keys of equal rigs equal)
        return tuple(sorted((p, float(v)) for p, v in values.items() if float(v) != self.initial[p]))

    def _get(self, values: Mapping[str, float]) -> tuple[StateSpace, ComplexArray]:
        from app.engine.structure.rig import build_rig, with_parameters

        key = self._key(values)
        if key not in self._cache:
            if len(self._cache) > 64:
                self._cache.clear()
            model = build_rig(with_parameters(self.rig, dict(key))).model
            g = self.G0 if not key else self.factor * model_response_flat(model, self.fds, self.channels)
            self._cache[key] = (model, g)
        return self._cache[key]

    def model(self, values: Mapping[str, float]) -> StateSpace:
        """The rig's closed-loop model with ``values`` (JSON path -> value) in place."""
        return self._get(values)[0]

    def response(self, values: Mapping[str, float]) -> ComplexArray:
        """The rebuilt rig's response at the flat points, in the measurement's units."""
        return self._get(values)[1]

    def description(self, values: Mapping[str, float]) -> Any:
        from app.engine.structure.rig import with_parameters

        return with_parameters(self.rig, dict(values)) if values else self.rig


def parameter_values(effects: Sequence[Effect]) -> dict[str, float]:
    """The rig parameters the accepted parameter errors set, in acceptance order."""
    return {e.target["parameter"]: float(e.theta[0]) for e in effects
            if e.kind == "parameter_error" and "rig" in e.data and "members" not in e.data}


def settle_parameter_errors(effects: Sequence[Effect]) -> list[Effect]:
    """The effects with every parameter error's response change telescoped at the current values:
    member j's change is ``R(p_1..p_j) - R(p_1..p_{j-1})`` (acceptance order), so the sum of the
    changes is the rig rebuilt with all of them, exactly."""
    out: list[Effect] = []
    vals: dict[str, float] = {}
    for e in effects:
        if e.kind != "parameter_error" or "rig" not in e.data:
            out.append(e)
            continue
        rr: RigResponses = e.data["rig"]
        path, v = e.target["parameter"], float(e.theta[0])
        before = dict(vals)
        vals[path] = v
        prev = rr.response(before)
        add = rr.response(vals) - prev

        def add_at(x: float, before: dict[str, float] = before, path: str = path, prev: ComplexArray = prev,
                   rr: RigResponses = rr) -> ComplexArray:
            return rr.response({**before, path: float(x)}) - prev
        out.append(Effect(e.kind, e.target, e.theta, {**e.data, "add": add, "add_at": add_at}))
    return out


def linearise_parameter_errors(effects: Sequence[Effect]) -> list[Effect]:
    """The effects with every parameter error's change linear in its value about the current values:
    ``add_j(x) = a_j + dR/dp_j (x - p_j)``, the derivative of the rig rebuilt with *all* of them
    (one rebuild per parameter), so the sum is the joint first-order expansion of the rebuild."""
    settled = settle_parameter_errors(effects)
    vals = parameter_values(settled)
    out: list[Effect] = []
    for e in settled:
        if e.kind != "parameter_error" or "rig" not in e.data:
            out.append(e)
            continue
        rr: RigResponses = e.data["rig"]
        path, v = e.target["parameter"], float(e.theta[0])
        h = SENSITIVITY_STEP * abs(v)
        slope = (rr.response({**vals, path: v + h}) - rr.response(vals)) / h
        a0 = e.data["add"]

        def lin(x: float, a0: ComplexArray = a0, slope: ComplexArray = slope, v: float = v) -> ComplexArray:
            return a0 + slope * (float(x) - v)
        out.append(Effect(e.kind, e.target, e.theta, {**e.data, "add_at": lin}))
    return out


def mark_jointly_refined(e: Effect) -> Effect:
    """A parameter error whose confidence is now the joint fit's covariance."""
    if e.kind != "parameter_error":
        return e
    return Effect(e.kind, e.target, e.theta, {**e.data, "jointly_refined": True})


def rebuilt_model(effects: Sequence[Effect]) -> StateSpace | None:
    """The rig rebuilt with every accepted parameter error (None without one)."""
    phys = [e for e in effects if e.kind == "parameter_error" and "rig" in e.data]
    if not phys:
        return None
    return phys[0].data["rig"].model(parameter_values(phys))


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
    paths = list(dict.fromkeys(parameters if parameters is not None else default_parameters(rig)))
    initial = {p: float(get_parameter(rig, p)) for p in paths}
    return _ParameterProposer(RigResponses(rig, fds, channels, sh.factor, sh.G0, initial), model, paths)


def _weighted(sh: Shared, parts: Parts, dG: ComplexArray) -> FloatArray:
    """A response change as the noise-normalised real vector the least squares sees."""
    r = parts.out_mult * dG * parts.in_mult / sh.sigma
    return np.sqrt(2.0) * np.concatenate([r.real, r.imag])


def _multiple_correlation(s: FloatArray, basis: Sequence[FloatArray]) -> float:
    """The cosine between ``s`` and its projection on the span of ``basis`` (1: inside the span)."""
    if not basis or float(s @ s) == 0.0:
        return 0.0
    B = np.column_stack(basis)
    coef, *_ = np.linalg.lstsq(B, s, rcond=None)
    proj = B @ coef
    return float(np.sqrt(max(float(proj @ proj), 0.0) / float(s @ s)))


class _ParameterProposer:
    """Proposes ``parameter_error`` candidates on top of the accepted effects (see the module docstring)."""

    def __init__(self, rr: RigResponses, model: StateSpace, paths: list[str]) -> None:
        self.rr, self.model, self.paths = rr, model, paths

    def __call__(self, sh: Shared, parts: Parts, accepted: Sequence[Effect]) -> list[Effect]:
        from app.engine.structure.calibrate import CONFOUNDED_CORRELATION

        base = parameter_values(accepted)
        free = [p for p in self.paths if p not in base]
        if not free:
            return []
        R_base = self.rr.response(base)
        targets, lam0 = self._targets(sh, parts, accepted, base)
        sens, poles = self._sensitivities(sh, parts, base, R_base, free)
        ctx = _Context(sh, parts, base, R_base)
        basis = [sens[p] for p in base if p in sens]
        leaders: list[tuple[float, str, float]] = []
        confounded: dict[str, list[tuple[str, float, float, float]]] = {}
        for chi, path, guess in self._screen(ctx, targets, lam0, poles, free):
            if _multiple_correlation(sens[path], basis) > CONFOUNDED_CORRELATION:
                sh.extra.setdefault("parameter_confounded", {})[path] = (tuple(base), (
                    f"{path} was not moved: its effect on the response lies in the span of the parameters already "
                    f"moved ({', '.join(base)}), so the data cannot tell it apart from them"))
                continue
            lead = self._confounded_leader(sens, path, [p for _, p, _ in leaders], CONFOUNDED_CORRELATION)
            if lead is not None:
                confounded.setdefault(lead[0], []).append((path, *lead[1:]))
                continue
            leaders.append((chi, path, guess))
        out = []
        refined: dict[str, tuple[float, float]] = {}
        for rank, (_chi, path, guess) in enumerate(leaders):
            if rank >= 2:
                # reported with the screen's value and score, not refined
                out.append(self._effect(ctx, path, guess, None, confounded.get(path), screened_only=True))
                continue
            got = self._refine(ctx, path, self._calibrated_start(base, path, guess, targets))
            if got is None:
                continue
            refined[path] = got
            out.append(self._effect(ctx, path, got[0], got[1], confounded.get(path)))
        if refined and len(leaders) > 1:
            group = self._group(ctx, sens, [p for _, p, _ in leaders], refined, confounded, len(free))
            if group is not None:
                out.append(group)
        return out

    def _effect(self, ctx: _Context, path: str, value: float, sd: float | None,
                conf: list[tuple[str, float, float, float]] | None, screened_only: bool = False,
                fitted_with: Sequence[str] = ()) -> Effect:
        """A single-parameter candidate whose response change is relative to the accepted ones."""
        rr, base, R_base = self.rr, dict(ctx.base), ctx.R_base

        def add_at(x: float) -> ComplexArray:
            return rr.response({**base, path: float(x)}) - R_base
        data: dict[str, Any] = {"rig": rr, "initial_value": rr.initial[path], "std": sd, "add": add_at(value),
                                "add_at": add_at, "confounded": list(conf or []), "fitted_with": list(fitted_with)}
        if screened_only:
            data["screened_only"] = True
        return Effect("parameter_error", {"parameter": path}, (float(value),), data)

    def _targets(self, sh: Shared, parts: Parts, accepted: Sequence[Effect],
                 base: dict[str, float]) -> tuple[list[dict[str, Any]], dict[int, complex]]:
        """The measured frequency of each visible mode of the rig as it stands (the accepted parameter
        errors in place): a cheap fitted mode shift on top of the accepted effects; and its poles."""
        model = self.model if not base else self.rr.model(base)
        md = modal_data(model, sh if not base else replace(sh, extra={}))
        if md is None:
            return [], {}
        targets = []
        for mi, k in candidate_modes(sh, md, limit=4):
            fit = fit_effects([propose_mode_shift(sh, parts, md, mi, k)], list(accepted), sh)
            targets.append({"mode": mi + 1, "value": float(fit.effects[0].theta[0])})
        lam0 = {int(tg["mode"]): complex(md["lam"][md["modes"][int(tg["mode"]) - 1]]) for tg in targets}
        return targets, lam0

    def _sensitivities(self, sh: Shared, parts: Parts, base: dict[str, float], R_base: ComplexArray,
                       free: Sequence[str]) -> tuple[dict[str, FloatArray], dict[str, np.ndarray]]:
        """Each parameter's weighted log-sensitivity of the response (one rebuild each, the accepted ones
        too) and, for the free ones, the poles of that rebuild."""
        sens: dict[str, FloatArray] = {}
        poles: dict[str, np.ndarray] = {}
        for path in [*base, *free]:
            v = base.get(path, self.rr.initial[path])
            vals = {**base, path: v * float(np.exp(SENSITIVITY_STEP))}
            try:
                R = self.rr.response(vals)
                if path not in base:
                    poles[path] = np.linalg.eigvals(self.rr.model(vals).A)
            except EngineError:
                continue
            sens[path] = _weighted(sh, parts, (R - R_base) / SENSITIVITY_STEP)
        return sens, poles

    def _screen(self, ctx: _Context, targets: list[dict[str, Any]], lam0: dict[int, complex],
                poles: dict[str, np.ndarray], free: Sequence[str]) -> list[tuple[float, str, float]]:
        """Every free parameter: the linear step (from its rebuild's poles) that best moves the visible
        modes to the measured frequencies, and the chi-square there; best first."""
        screened = []
        for path in free:
            if path not in poles:
                continue
            v0 = ctx.base.get(path, self.rr.initial[path])
            S, tg = [], []
            for target in targets:
                lam = lam0[int(target["mode"])]
                moved = poles[path][np.argmin(np.abs(poles[path] - lam))]
                S.append((np.log(abs(moved)) - np.log(abs(lam))) / SENSITIVITY_STEP)
                tg.append(np.log(target["value"] / abs(lam)))
            Sa, ta = np.asarray(S), np.asarray(tg)
            delta = float(Sa @ ta / (Sa @ Sa)) if Sa.size and float(Sa @ Sa) > 1e-12 else 0.0
            delta = float(np.clip(delta, -np.log(FACTOR_LIMIT), np.log(FACTOR_LIMIT)))
            try:
                screened.append((ctx.chi_at(self.rr, path, v0 * np.exp(delta)), path, v0 * np.exp(delta)))
            except EngineError:
                continue
        screened.sort()
        return screened

    def _confounded_leader(self, sens: dict[str, FloatArray], path: str, leaders: Sequence[str],
                           threshold: float) -> tuple[str, float, float, float] | None:
        """The better-ranked parameter ``path`` cannot be told apart from, as (leader, correlation of the
        two estimates, coefficient a of ``leader + a * path`` the data determine, the value of ``path``);
        None when the data separate it from every leader."""
        s = sens[path]
        for lead in leaders:
            t = sens[lead]
            norm = float(np.sqrt((s @ s) * (t @ t)))
            if norm == 0.0:
                continue  # a parameter the response does not see is no one's partner
            cos = float(s @ t) / norm
            if abs(cos) > threshold:
                # s ~ alpha t: the data fix d log(leader) + alpha d log(path), i.e. leader + a * path with
                # a = alpha * leader / path (linearised at the model's values)
                alpha = float(s @ t) / float(t @ t)
                a = alpha * self.rr.initial[lead] / self.rr.initial[path]
                return lead, -cos, a, self.rr.initial[path]
        return None

    def _calibrated_start(self, base: dict[str, float], path: str, guess: float,
                          targets: list[dict[str, Any]]) -> float:
        """The parameter calibrated to the measured mode frequencies (the screen's guess if that fails)."""
        from app.engine.structure.calibrate import calibrate

        if not targets:
            return guess
        v0 = self.rr.initial[path]
        try:
            cal = calibrate(self.rr.description(base), {"natural_frequencies_rad_s": targets},
                            [{"path": path, "lower": v0 / FACTOR_LIMIT, "upper": v0 * FACTOR_LIMIT}],
                            max_evaluations=20)
            return float(cal.parameters[0].value)
        except EngineError:
            return guess

    def _refine(self, ctx: _Context, path: str, start: float) -> tuple[float, float] | None:
        """The chi-square minimum from ``start`` (Gauss-Newton on ``log p``) and its std from the
        Fisher information (NaN when the data do not determine it); None when a trial rig is invalid."""
        try:
            vals, _chi, cov = self._joint(ctx, {path: float(np.clip(start, self.rr.initial[path] / FACTOR_LIMIT,
                                                                     self.rr.initial[path] * FACTOR_LIMIT))})
        except EngineError:
            return None
        v = vals[path]
        var = float(cov[0, 0]) if cov is not None else float("nan")
        return v, v * float(np.sqrt(var)) if var > 0 else float("nan")

    def _group(self, ctx: _Context, sens: dict[str, FloatArray], leaders: Sequence[str],
               refined: dict[str, tuple[float, float]], confounded: dict[str, list[tuple[str, float, float, float]]],
               n_tried: int) -> Effect | None:
        """The best parameter plus every further separable one whose joint fit improves the chi-square
        significantly (forward selection in screen order), as one candidate; None for fewer than two."""
        from app.engine.structure.calibrate import CONFOUNDED_CORRELATION

        first = leaders[0]
        if first not in refined:
            return None
        vals = {first: refined[first][0]}
        chi = ctx.chi_at(self.rr, first, vals[first])
        cov: FloatArray | None = None
        need = max(float(np.log(2.0 * ctx.sh.n)), float(stats.chi2.isf(ALPHA_MEMBER / max(n_tried, 1), 1)))
        for q in leaders[1:]:
            if len(vals) >= MAX_GROUP:
                break
            if _multiple_correlation(sens[q], [sens[p] for p in vals]) > CONFOUNDED_CORRELATION:
                continue
            try:
                trial, chi_t, cov_t = self._joint(ctx, {**vals, q: self.rr.initial[q]})
            except EngineError:
                continue
            if chi - chi_t > need:
                vals, chi, cov = trial, chi_t, cov_t
        if len(vals) < 2:
            return None
        names = list(vals)
        sd = np.full(len(names), np.nan) if cov is None else np.sqrt(np.clip(np.diag(cov), 0.0, None))
        members = [self._effect(ctx, p, vals[p], float(vals[p] * sd[k]), confounded.get(p),
                                fitted_with=[q for q in names if q != p]) for k, p in enumerate(names)]
        add = self.rr.response({**ctx.base, **vals}) - ctx.R_base
        return Effect("parameter_error", {"parameter": " + ".join(names)}, tuple(vals[p] for p in names),
                      {"members": members, "add": add})

    def _joint(self, ctx: _Context, start: dict[str, float]) -> tuple[dict[str, float], float, FloatArray | None]:
        """Gauss-Newton on ``log p`` of several parameters at once (one rebuild per parameter and iteration,
        steps halved while they do not lower the chi-square): the values, the chi-square and the covariance
        of ``log p``."""
        from app.engine.diagnose.base import gauss_newton_covariance

        names = list(start)
        lo = np.log(np.array([self.rr.initial[p] for p in names]) / FACTOR_LIMIT)
        hi = np.log(np.array([self.rr.initial[p] for p in names]) * FACTOR_LIMIT)
        x = np.log(np.array([start[p] for p in names]))

        def at(x: FloatArray) -> tuple[FloatArray, ComplexArray]:
            R = self.rr.response({**ctx.base, **dict(zip(names, np.exp(x).tolist(), strict=True))})
            return ctx.residual(R), R

        r, R = at(x)
        chi = float(r @ r)
        J = np.zeros((r.size, len(names)))
        for _ in range(8):
            for k in range(len(names)):
                xk = x.copy()
                xk[k] += SENSITIVITY_STEP
                J[:, k] = _weighted(ctx.sh, ctx.parts, self.rr.response(
                    {**ctx.base, **dict(zip(names, np.exp(xk).tolist(), strict=True))}) - R) / SENSITIVITY_STEP
            dx = np.clip(np.linalg.lstsq(J, r, rcond=None)[0], -0.1, 0.1)
            for _half in range(4):
                xt = np.clip(x + dx, lo, hi)
                rt, Rt = at(xt)
                if float(rt @ rt) < chi:
                    break
                dx = dx / 2.0
            else:
                break
            step = float(np.max(np.abs(xt - x)))
            gain = chi - float(rt @ rt)
            x, r, R, chi = xt, rt, Rt, float(rt @ rt)
            # a chi-square gain of 1e-3 is a thousandth of its own standard deviation (sqrt(2 dof))
            if step < 1e-6 or gain < 1e-3:
                break
        cov = gauss_newton_covariance(J) if np.all(np.isfinite(J)) else None
        return dict(zip(names, np.exp(x).tolist(), strict=True)), chi, cov


class _Context:
    """What a proposal round works against: the comparison, the accepted effects' parts, the parameter
    values they set and the rig's response with them."""

    def __init__(self, sh: Shared, parts: Parts, base: dict[str, float], R_base: ComplexArray) -> None:
        self.sh, self.parts, self.base, self.R_base = sh, parts, base, R_base

    def residual(self, R: ComplexArray) -> FloatArray:
        """The normalised residual with the rig's response ``R`` in place of ``R_base``."""
        p = self.parts
        r = (self.sh.Gm - p.out_mult * (self.sh.G0 + p.add + R - self.R_base) * p.in_mult) / self.sh.sigma
        return np.sqrt(2.0) * np.concatenate([r.real, r.imag])

    def chi_at(self, rr: RigResponses, path: str, value: float) -> float:
        r = self.residual(rr.response({**self.base, path: value}))
        return float(r @ r)


def confounded_notes(effects: Sequence[Effect], sh: Shared) -> list[str]:
    """One line per accepted parameter error with parameters the data cannot tell apart from it, and
    per parameter left unmoved because it lies in the span of the moved ones."""
    out = []
    kind = ParameterError()
    moved = set(parameter_values(effects))
    for e in effects:
        if e.kind != "parameter_error" or not e.data.get("confounded"):
            continue
        p = kind.parameters(e, np.asarray(e.theta))
        others = ", ".join(c["parameter"] for c in p["confounded_with"])
        corr = ", ".join(f"{c['correlation']:+.4f}" for c in p["confounded_with"])
        out.append(f"{p['parameter']} and {others} are confounded by the data (correlation {corr}): only "
                   f"{p['combination']} is determined, {p['combination_value']:.6g} (was "
                   f"{p['combination_initial_value']:.6g}); the value of {p['parameter']} holds with {others} at "
                   "the model's value; fix all but one of them (or measure one) to separate them")
    for path, (by, text) in (sh.extra.get("parameter_confounded") or {}).items():
        if path not in moved and set(by) <= moved:
            out.append(str(text))
    return out
