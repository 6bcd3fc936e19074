"""``diagnose``: residual, noise test, effect search, augmentation and impact (issue 6).

Examples
--------
>>> import numpy as np
>>> from app.engine.core.statespace import StateSpace
>>> from app.engine.core.fdata import FrequencyData
>>> from app.engine.core.frequency import frequency_response
>>> from app.engine.diagnose import diagnose
>>> sys = StateSpace.from_arrays([[0, 1], [-1e4, -4.0]], [[0], [1e4]], [[1.0, 0]], inputs=["w"], outputs=["y_t"])
>>> w = np.geomspace(10, 1000, 200)
>>> g = frequency_response(sys, w)[0, 0] * 1.2          # a sensor reading 20 % high
>>> rng = np.random.default_rng(0)
>>> sd = np.full(w.size, 0.01)
>>> g = g + sd / np.sqrt(2) * (rng.standard_normal(w.size) + 1j * rng.standard_normal(w.size))
>>> rep = diagnose(sys, [FrequencyData(w, (("y_t", "w"),), g[None, :], std=sd[None, :])],
...                effects=["sensor_gain"])
>>> rep.effects[0]["kind"], round(rep.effects[0]["parameters"]["gain"], 2)
('sensor_gain', 1.2)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from app.engine.core.errors import EngineError, InvalidParameterError
from app.engine.core.fdata import FrequencyData
from app.engine.core.jsonable import nullable_floats, plain
from app.engine.core.statespace import StateSpace, natural_frequency_damping, sort_poles
from app.engine.core.threads import blas_threads
from app.engine.diagnose.augment import DEFAULT_PADE_ORDER, AugmentedModel, augment
from app.engine.diagnose.base import KINDS, public_confidence, response_of
from app.engine.diagnose.modes import modal_data
from app.engine.diagnose.residual import (
    ALPHA_RESIDUAL,
    Shared,
    build_shared,
    error_figures,
    noise_nrmse,
    residual_test,
    white_but_large,
)
from app.engine.diagnose.search import ALL_KINDS, DEFAULT_MAX_EFFECTS, PhysicalProposer, search
from app.engine.identification.units_check import units_check

#: Upper limit on max_effects (each effect is a round of the search).
MAX_EFFECTS_LIMIT = 8


@dataclass(frozen=True)
class DiagnosisReport:
    """What the diagnosis found; :meth:`to_dict` is the API and CLI report contract."""

    noise_level: float
    noise_source: str
    noise: dict[str, Any]
    residual_test: dict[str, Any]
    residual_test_after: dict[str, Any]
    error_before: dict[str, Any]
    effects: list[dict[str, Any]]
    rejected: list[dict[str, Any]]
    error_after: dict[str, Any]
    impact: dict[str, Any]
    verdict: str
    stop_reason: str
    shared_channels: list[dict[str, str]]
    levels: list[float | None]
    notes: list[str] = field(default_factory=list)
    augmented: AugmentedModel | None = None
    extra: dict[str, Any] = field(default_factory=dict)
    units_check: dict[str, Any] = field(default_factory=dict)
    dropped: list[dict[str, Any]] = field(default_factory=list)

    def to_dict(self, augmented_model_id: Any = None, inline_model: bool = False) -> dict[str, Any]:
        """The report; ``augmented_model_id`` from the service, or the model inline (CLI)."""
        out: dict[str, Any] = {
            "noise_level": self.noise_level,
            "noise_source": self.noise_source,
            "noise": dict(self.noise),
            "residual_test": dict(self.residual_test),
            "residual_test_after": dict(self.residual_test_after),
            "error_before": self.error_before,
            "effects": self.effects,
            "rejected": self.rejected,
            "dropped": self.dropped,
            "error_after": self.error_after,
            "augmented_model_id": augmented_model_id,
            "impact": self.impact,
            "verdict": self.verdict,
            "stop_reason": self.stop_reason,
            "shared_channels": self.shared_channels,
            "levels": self.levels,
            "notes": list(self.notes),
            "units_check": dict(self.units_check),
        }
        if self.augmented is not None:
            out["augmentation"] = {
                k: v for k, v in self.augmented.to_dict().items() if k != "model"
            }
        if inline_model:
            out.pop("augmented_model_id")
            out["augmented_model"] = None if self.augmented is None else self.augmented.model.to_dict()
        return plain(out)  # the one JSON policy: a number that is not finite is refused


def _nullable_confidence(conf: dict[str, Any]) -> dict[str, Any]:
    """A parameter's std and 95 % interval are null when the data do not determine it
    (a singular covariance); documented in docs/service.md."""
    return {k: nullable_floats(v) if isinstance(v, dict) else v for k, v in conf.items()}


def _check_request(effects: Sequence[str] | None, max_effects: int | None) -> tuple[list[str], int]:
    if effects is None:
        allowed = list(ALL_KINDS)
    else:
        if isinstance(effects, str) or not all(isinstance(e, str) for e in effects):
            raise InvalidParameterError("effects must be a list of effect kinds", field="effects")
        unknown = [e for e in effects if e not in ALL_KINDS]
        if unknown:
            raise InvalidParameterError(
                f"unknown effect kind(s) {unknown}; choose from {list(ALL_KINDS)}", field="effects"
            )
        if not effects:
            raise InvalidParameterError("effects must name at least one kind (or be omitted)", field="effects")
        allowed = list(dict.fromkeys(effects))
    if max_effects is None:
        n = DEFAULT_MAX_EFFECTS
    else:
        if isinstance(max_effects, bool) or not isinstance(max_effects, (int, np.integer)):
            raise InvalidParameterError("max_effects must be an integer", field="max_effects")
        if not 1 <= int(max_effects) <= MAX_EFFECTS_LIMIT:
            raise InvalidParameterError(f"max_effects must lie in 1..{MAX_EFFECTS_LIMIT}", field="max_effects")
        n = int(max_effects)
    return allowed, n


def diagnose(
    model: StateSpace,
    measurements: Sequence[FrequencyData],
    effects: Sequence[str] | None = None,
    max_effects: int | None = None,
    rig: Any = None,
    n_averages: int | None = None,
    pade_order: int = DEFAULT_PADE_ORDER,
    alpha: float = ALPHA_RESIDUAL,
    b_max_output: str = "y_t",
    b_max_input: str = "w",
    rig_parameters: Sequence[str] | None = None,
) -> DiagnosisReport:
    """Find what a model lacks against a measurement, add it, and report before and after.

    Parameters
    ----------
    model
        Any model (FE, reduced, identified); for ``parameter_error`` also ``rig``.
    measurements
        One FrequencyData per excitation level (several levels enable ``nonlinearity``).
    effects
        Kinds the search may use (all when None): ``time_delay``, ``actuator_lag``,
        ``sensor_lag``, ``input_gain``, ``sensor_gain``, ``unmodeled_mode``,
        ``mode_shift``, ``parameter_error``, ``mode_participation``, ``nonlinearity``.
    max_effects
        Most effects to accept (default 4).
    rig
        The rig description (``app.engine.structure.rig.RigDescription``) the model was built
        from, for ``parameter_error`` (see :mod:`app.engine.diagnose.physical`); ignored
        when the model is not that rig's build.
    rig_parameters
        JSON paths of the rig parameters ``parameter_error`` may move (default: the
        materials' moduli and the actuators' k_s, K_P and K_D).
    n_averages
        Averages behind a coherence column, to turn coherence into a noise level.
    pade_order
        Order of the Pade approximant of each delay in the augmented state space.
    alpha
        Significance level of the residual tests.
    b_max_output, b_max_input
        The channel of the impact analysis (``g_yt,w`` of the seed, eq. 5.15).

    Returns
    -------
    DiagnosisReport

    Raises
    ------
    UnknownChannelError
        No shared channel (``field="measurement_id"``).
    InvalidParameterError
        Unknown effect kinds, ``max_effects`` out of range, too few points to estimate the noise.
    """
    allowed, n_max = _check_request(effects, max_effects)
    if not 0 < alpha < 0.5:
        raise InvalidParameterError("alpha must lie in (0, 0.5)", field="alpha")
    if isinstance(pade_order, bool) or not isinstance(pade_order, (int, np.integer)) or not 1 <= pade_order <= 10:
        raise InvalidParameterError("pade_order must be an integer in 1..10", field="pade_order")
    # Every least-squares step factorises a tall, thin Jacobian (thousands x a few):
    # multithreaded BLAS only adds contention there (measured 60x slower on a loaded
    # 2-core machine), so the diagnosis runs its linear algebra on one thread.
    with blas_threads():
        return _diagnose(model, measurements, allowed, n_max, rig, n_averages, pade_order, alpha,
                         b_max_output, b_max_input, rig_parameters)


def _diagnose(
    model: StateSpace,
    measurements: Sequence[FrequencyData],
    allowed: list[str],
    n_max: int,
    rig: Any,
    n_averages: int | None,
    pade_order: int,
    alpha: float,
    b_max_output: str,
    b_max_input: str,
    rig_parameters: Sequence[str] | None,
) -> DiagnosisReport:
    sh = build_shared(model, measurements, n_averages)
    # units first: a pure units factor (mm read as m, Hz read as rad/s) is not a physical effect
    uc = units_check(model, measurements)
    R0 = sh.Gm - sh.G0
    test0 = residual_test(R0, sh, alpha)
    err0 = error_figures(sh, sh.G0)
    # the modal kinds need the model's modes, and so does the unmodelled mode: a peak on one of the
    # model's own modes is a misfit of that mode, whichever other kinds were asked for
    md = modal_data(model, sh) if any(k in allowed for k in ("mode_shift", "nonlinearity", "mode_participation",
                                                              "unmodeled_mode")) else None
    physical: PhysicalProposer | None = None
    if rig is not None and "parameter_error" in allowed and uc.consistent:
        from app.engine.diagnose.physical import proposer

        physical = proposer(rig, model, measurements, sh, rig_parameters)
    white0 = white_but_large(test0, sh)
    if test0.explained or white0 or not uc.consistent:
        result_effects: list[dict[str, Any]] = []
        accepted = []
        rejected: list[dict[str, Any]] = []
        stop = "the residual is noise" if test0.explained else (
            "the residual is white (no structure to explain) but larger than the stated noise") if white0 else (
            "units mismatch: no effect is searched for until the units agree")
        steps = []
        cov: dict[int, Any] = {}
        dropped = []
    else:
        res = search(sh, allowed, n_max, md, physical, alpha)
        accepted, steps, rejected, stop, cov = res.accepted, res.steps, res.rejected, res.stop_reason, res.covariance
        result_effects = []
        dropped = res.dropped
    scale = 1.0
    G_final = response_of(accepted, sh)
    test1 = residual_test(sh.Gm - G_final, sh, alpha)
    if sh.noise.source == "estimated":
        dof = 2 * sh.n - sum(len(e.theta) for e in accepted)
        scale = max(1.0, test1.chi_square / max(dof, 1))
    for j, st in enumerate(steps):
        e = accepted[j]
        kind = KINDS[e.kind]
        params = kind.parameters(e, np.asarray(e.theta, dtype=np.float64))
        evidence = kind.evidence(e, sh)
        evidence += (f"; chi-square {st.chi_before:.5g} -> {st.chi_after:.5g} "
                     f"(likelihood ratio {st.chi_before - st.chi_after:.4g} on {st.n_params} parameter(s), "
                     f"p = {st.p_value:.3g}, BIC score {st.score:.4g})")
        if st.equivalents:
            evidence += "; the data explain it equally well as " + ", ".join(st.equivalents)
        result_effects.append({
            "kind": e.kind,
            "parameters": params,
            "confidence": _nullable_confidence(public_confidence(e, cov.get(j), scale)),
            "evidence": evidence,
            "error_after": _summary(error_figures(sh, response_of(accepted[: j + 1], sh))),
            "chi_square_improvement": float(st.chi_before - st.chi_after),
            "n_params": st.n_params,
            "p_value": float(st.p_value),
            "score": float(st.score),
            "equivalent_to": list(st.equivalents),
            "realised": e.kind != "nonlinearity",
        })
    err1 = error_figures(sh, G_final)
    verdict = uc.message if not uc.consistent else _verdict(test0, test1, white0, bool(accepted), sh)
    notes = [str(sh.extra["parameter_error_note"])] if "parameter_error_note" in sh.extra else []
    if physical is not None:
        from app.engine.diagnose.physical import confounded_notes

        notes += confounded_notes(accepted, sh)
    if rig is None and "parameter_error" in allowed and effects_requested_physical(allowed):
        notes.append("parameter_error needs the rig the model was built from; it was not tried")
    if any(e.kind == "nonlinearity" for e in accepted):
        notes.append("a level-dependent mode has no linear realisation: the augmented model leaves it out; "
                     "use the per-level parameters to bracket b_max")
    aug = augment(model, accepted, sh, pade_order) if any(e.kind != "nonlinearity" for e in accepted) else None
    impact = _impact(model, aug, sh, b_max_output, b_max_input)
    nz = {
        "source": sh.noise.source, "nrmse": noise_nrmse(sh),
        "sigma_rms": float(np.sqrt(np.mean(sh.sigma**2))),
        "estimate_dof": None if not np.isfinite(sh.noise.dof) else float(sh.noise.dof),
    }
    return DiagnosisReport(
        noise_level=noise_nrmse(sh), noise_source=sh.noise.source, noise=nz,
        residual_test=test0.to_dict(), residual_test_after=test1.to_dict(), error_before=err0,
        effects=result_effects, rejected=rejected, error_after=err1, impact=impact, verdict=verdict,
        stop_reason=stop, shared_channels=[{"output": o, "input": i} for o, i in sh.channels],
        levels=list(sh.levels), notes=notes, augmented=aug, units_check=uc.to_dict(), dropped=dropped,
    )


def _verdict(test0: Any, test1: Any, white0: bool, found: bool, sh: Shared) -> str:
    """The one-line verdict from the residual tests before (``test0``) and after (``test1``) the effects."""
    if test0.explained:
        return "no effect: the residual is noise"
    if white0:
        return (f"no effect: the residual is white, so there is nothing systematic to explain, but "
                f"{np.sqrt(test0.statistic):.3g} times the stated noise; the noise level (std or coherence) "
                "is understated, or the data are not from this system")
    if not found:
        return "unexplained: the residual is more than noise but no candidate effect explains it"
    if test1.explained:
        return "explained: after the effects the residual is noise"
    if white_but_large(test1, sh):
        return ("explained up to white noise: after the effects the residual has no structure left, "
                "but it is larger than the stated noise level")
    return "partly explained: the effects found improve the model but the residual is still more than noise"


def effects_requested_physical(allowed: Sequence[str]) -> bool:
    """True when the caller asked for parameter_error explicitly (not just 'all kinds')."""
    return list(allowed) != list(ALL_KINDS)


def _summary(fig: dict[str, Any]) -> dict[str, Any]:
    return {k: fig[k] for k in ("nrmse", "fit_percent", "db_rms", "phase_rms_deg")}


def poles_in_band(sys: StateSpace, omega_max: float) -> list[dict[str, float]]:
    """Poles with natural frequency up to twice the top measured frequency (the relevant ones)."""
    p = sort_poles(sys.poles())
    wn, z = natural_frequency_damping(p)
    keep = wn <= 2.0 * omega_max
    return [
        {"real": float(x.real), "imag": float(x.imag), "omega_rad_s": float(a), "zeta": float(b)}
        for x, a, b in zip(p[keep], wn[keep], z[keep], strict=True)
    ]


def _impact(model: StateSpace, aug: AugmentedModel | None, sh: Shared, out: str, inp: str) -> dict[str, Any]:
    """b_max and poles before and after; b_max is null, with the reason, where it cannot be had."""
    wmax = float(sh.omega_rad_s.max())
    after = aug.model if aug is not None else model
    impact: dict[str, Any] = {
        "b_max_before": None, "b_max_after": None,
        "poles_before": poles_in_band(model, wmax), "poles_after": poles_in_band(after, wmax),
        "n_states_before": model.n_states, "n_states_after": after.n_states,
        "poles_band_rad_s": 2.0 * wmax, "b_max_channel": {"output": out, "input": inp},
        "b_max_note": None,
    }
    notes = []
    try:
        from app.engine.stability.bmax import b_max
    except ImportError:
        impact["b_max_note"] = "the stability module is not available"
        return impact
    for key, sys in (("b_max_before", model), ("b_max_after", after)):
        if out not in sys.outputs or inp not in sys.inputs:
            notes.append(f"{key}: the model has no {out}/{inp} channel")
            continue
        if not sys.is_stable():
            bad = [complex(p) for p in sys.poles() if p.real >= 0][:2]
            notes.append(f"{key}: b_max needs a stable model; poles {', '.join(f'{p:.4g}' for p in bad)} are unstable")
            continue
        try:
            r = b_max(sys, output=out, input=inp)
        except EngineError as exc:
            notes.append(f"{key}: {exc.detail}")
            continue
        impact[key] = float(r.b_max)
        impact[key.replace("b_max", "chatter_frequency") + "_rad_s"] = float(r.chatter_frequency_rad_s)
    if notes:
        impact["b_max_note"] = "; ".join(notes)
    return impact
