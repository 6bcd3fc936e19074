"""Greedy forward selection of effects, paying for parameters (issue 6, step 5).

Each round fits every candidate (every kind, input, output and mode) on top of the
effects accepted so far, and accepts the best one only when

1. its chi-square improvement ``Delta`` is significant by the likelihood-ratio test:
   for Gaussian noise of known sigma, ``Delta`` is chi-square with ``k`` degrees of
   freedom (k = the candidate's parameters) when the candidate is not there (Wilks'
   theorem), and ``p < alpha / M`` with M the number of candidates tried in the round
   (Bonferroni: the best of M is the one being tested);
2. it pays for its parameters by the Bayesian information criterion,
   ``score = Delta - k ln(2 N) > 0`` (Schwarz 1978), the score that ranks candidates
   with different numbers of parameters;
3. its parameters are physically plausible (each kind states its limits).

Then all accepted effects are refined jointly, and the next round starts, until the
residual passes the noise test of :mod:`.residual`, nothing significant is left, or
``max_effects`` are accepted. Every candidate not accepted is kept with its score and
the reason, so the choice can be audited.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy import stats

from app.engine.core.jsonable import nullable, nullable_floats
from app.engine.diagnose.base import KINDS, Effect, Fit, Parts, fit_effects, parts_of, response_of
from app.engine.diagnose.delay import propose_delays
from app.engine.diagnose.dynamics import propose_gain, propose_lag
from app.engine.diagnose.modes import candidate_modes, propose_mode_shift, propose_unmodeled
from app.engine.diagnose.nonlinear import propose_nonlinearity
from app.engine.diagnose.participation import propose_participation
from app.engine.diagnose.residual import (
    ALPHA_RESIDUAL,
    Shared,
    chi_square,
    residual_test,
    white_but_large,
)

#: Every kind the search knows, in the order ties are broken (simplest explanation first).
ALL_KINDS = (
    "input_gain", "sensor_gain", "time_delay", "actuator_lag", "sensor_lag", "mode_shift",
    "parameter_error", "mode_participation", "unmodeled_mode", "nonlinearity",
)
#: Family-wise significance level of each round's likelihood-ratio test.
ALPHA_LR = 0.01
DEFAULT_MAX_EFFECTS = 4

#: A physical-parameter proposer: (sh, parts, accepted) -> candidates (see physical.py).
PhysicalProposer = Callable[[Shared, Parts, Sequence[Effect]], list[Effect]]


@dataclass
class Step:
    """One accepted effect and the test that admitted it."""

    effect: Effect
    chi_before: float
    chi_after: float
    n_params: int
    p_value: float
    score: float
    equivalents: list[str] = field(default_factory=list)


@dataclass
class SearchResult:
    accepted: list[Effect]
    steps: list[Step]
    rejected: list[dict[str, Any]]
    covariance: dict[int, np.ndarray | None]
    stop_reason: str
    #: The accepted effects dropped by a re-test after a later joint refit (also in ``rejected``).
    dropped: list[dict[str, Any]] = field(default_factory=list)


def _n_params(e: Effect) -> int:
    return len(e.theta)


def _public(e: Effect) -> dict[str, Any]:
    return KINDS[e.kind].parameters(e, np.asarray(e.theta, dtype=np.float64))


def propose_all(
    sh: Shared,
    parts: Parts,
    allowed: Sequence[str],
    accepted: Sequence[Effect],
    md: dict[str, Any] | None,
    physical: PhysicalProposer | None,
) -> list[Effect]:
    """Every candidate of the allowed kinds not already accepted, with its initial guess."""
    taken = {e.label for e in accepted if e.kind != "unmodeled_mode"}
    moved = {int(e.target["mode_index"]) for e in accepted
             if e.kind in ("mode_shift", "nonlinearity", "mode_participation")}
    out: list[Effect] = []
    if "time_delay" in allowed:
        targets: list[dict[str, str]] = [{}]
        if len(sh.inputs) > 1:
            targets += [{"input": i} for i in sh.inputs]
        out += propose_delays(sh, parts, targets)
    for kind, side, names in (("input_gain", "input", sh.inputs), ("sensor_gain", "output", sh.outputs)):
        if kind in allowed:
            out += [propose_gain(sh, parts, kind, {side: n}) for n in names]
    for kind, side, names in (("actuator_lag", "input", sh.inputs), ("sensor_lag", "output", sh.outputs)):
        if kind in allowed:
            out += [propose_lag(sh, parts, kind, {side: n}) for n in names]
    # mode shifts are read off the model's own modes; once a rig parameter has been
    # moved (or a mode shifted) the two would describe different plants, so they exclude
    # each other within one diagnosis
    rebuilt = any(e.kind == "parameter_error" for e in accepted)
    shifted = any(e.kind in ("mode_shift", "nonlinearity", "mode_participation") for e in accepted)
    modal_kinds = ("mode_shift", "nonlinearity", "mode_participation")
    if md is not None and not rebuilt and any(k in allowed for k in modal_kinds):
        for mi, k in candidate_modes(sh, md):
            if mi in moved:
                continue
            if "mode_shift" in allowed:
                out.append(propose_mode_shift(sh, parts, md, mi, k))
            if "mode_participation" in allowed:
                out.append(propose_participation(sh, parts, md, mi, k))
            if "nonlinearity" in allowed and len(sh.levels) > 1:
                out.append(propose_nonlinearity(sh, parts, md, mi, k))
    if "parameter_error" in allowed and physical is not None and not shifted:
        out += physical(sh, parts, accepted)
    if "unmodeled_mode" in allowed:
        out += propose_unmodeled(sh, parts, model_modes=None if md is None else md["omega_zeta"])
    return [e for e in out if e.label not in taken or e.kind == "unmodeled_mode"]


def search(
    sh: Shared,
    allowed: Sequence[str],
    max_effects: int = DEFAULT_MAX_EFFECTS,
    md: dict[str, Any] | None = None,
    physical: PhysicalProposer | None = None,
    alpha: float = ALPHA_RESIDUAL,
) -> SearchResult:
    """Greedy forward search with joint refinement; see the module docstring."""
    accepted: list[Effect] = []
    steps: list[Step] = []
    rejected: list[dict[str, Any]] = []
    dropped: list[dict[str, Any]] = []
    cov: dict[int, np.ndarray | None] = {}
    penalty = float(np.log(2.0 * sh.n))
    chi_cur = chi_square(sh.Gm - sh.G0, sh.sigma)
    stop = "max_effects reached"
    for rnd in range(max_effects):
        test = residual_test(sh.Gm - response_of(accepted, sh), sh, alpha)
        if test.explained:
            stop = "the residual is noise"
            break
        if white_but_large(test, sh):
            # a white residual has no structure for an effect to explain: it is noise
            # larger than the stated level, not a missing effect
            stop = "the residual is white (no structure left to explain) but larger than the stated noise"
            break
        parts = parts_of(accepted, sh)
        cands = propose_all(sh, parts, allowed, accepted, md, physical)
        if not cands:
            stop = "no candidate effect left"
            break
        refinable = [e for e in accepted if KINDS[e.kind].refinable]
        fits = _fit_candidates(cands, accepted, sh)
        M = len(fits)
        rows = _score(fits, chi_cur, penalty, sh)
        eligible = [r for r in rows if r["implausible"] is None and r["p"] < ALPHA_LR / M and r["score"] > 0]
        order = {k: n for n, k in enumerate(ALL_KINDS)}
        eligible.sort(key=lambda r: (-r["score"], order.get(r["effect"].kind, 99)))
        if not eligible:
            for r in rows:
                rejected.append(_rejected_row(r, rnd, M, "not significant" if r["implausible"] is None else None))
            stop = "no significant, plausible candidate left"
            break
        best = eligible[0]
        equivalents = [
            r["effect"].label for r in rows
            if r is not best and r["k"] == best["k"]
            and abs(r["delta"] - best["delta"]) <= max(1e-4 * abs(best["delta"]), 1.0)
        ]
        # a level-dependent mode replaces the linear shift of the same mode
        for r in rows:
            if r is best:
                continue
            why = None
            if best["effect"].kind == "nonlinearity" and r["effect"].kind == "mode_shift" and \
                    r["effect"].target == best["effect"].target:
                why = "the mode moves with the excitation level (reported as a nonlinearity)"
            rejected.append(_rejected_row(r, rnd, M, why or (None if r["implausible"] else
                                                            f"smaller score than {best['effect'].label}")))
        n_before = len(accepted)
        accepted, chi_new = _accept(best, accepted, refinable, sh, cov)
        steps += _new_steps(accepted, n_before, chi_cur, chi_new, best, equivalents, penalty, sh)
        chi_cur = chi_new
        accepted, chi_cur = retest(accepted, steps, sh, chi_cur, penalty, cov, rejected, rnd, dropped)
    else:
        test = residual_test(sh.Gm - response_of(accepted, sh), sh, alpha)
        stop = "the residual is noise" if test.explained else "max_effects reached"
    # the steps keep the effects as accepted; report the jointly refined values
    for j, st in enumerate(steps):
        st.effect = accepted[j]
    return SearchResult(accepted, steps, rejected, cov, stop, dropped)


def _new_steps(accepted: list[Effect], n_before: int, chi_cur: float, chi_new: float, best: dict[str, Any],
               equivalents: list[str], penalty: float, sh: Shared) -> list[Step]:
    """The steps of the effects one acceptance added: one, or each member of a group of rig parameters
    with its share of the improvement (the chi-square with the members up to it, in their order; the
    shares add up to the group's)."""
    new = accepted[n_before:]
    if len(new) == 1:
        return [Step(new[0], chi_cur, chi_new, best["k"], best["p"], best["score"], equivalents)]
    chis = [chi_cur] + [chi_square(sh.Gm - response_of(accepted[: n_before + j + 1], sh), sh.sigma)
                        for j in range(len(new) - 1)] + [chi_new]
    out = []
    for j, e in enumerate(new):
        delta = chis[j] - chis[j + 1]
        out.append(Step(e, chis[j], chis[j + 1], 1, float(stats.chi2.sf(max(delta, 0.0), 1)), delta - penalty))
    return out


def _fit_candidates(cands: Sequence[Effect], accepted: list[Effect], sh: Shared) -> list[tuple[Effect, Fit]]:
    """Each candidate fitted on top of the accepted effects (these allowed to move with it)."""
    fits: list[tuple[Effect, Fit]] = []
    refinable = [e for e in accepted if KINDS[e.kind].refinable]
    fixed = [e for e in accepted if not KINDS[e.kind].refinable]
    for c in cands:
        if not KINDS[c.kind].refinable:
            # fitted by its own search when proposed (a rig rebuild per evaluation)
            chi_c = chi_square(sh.Gm - response_of([*accepted, c], sh), sh.sigma)
            fits.append((c, Fit((c,), chi_c, None, True, "fitted when proposed")))
            continue
        f = fit_effects([c], accepted, sh)
        if refinable:
            # let the accepted effects move with the candidate: an effect accepted
            # earlier may have absorbed part of this one (a mode's residue phase
            # soaking up a delay, say)
            jf0 = fit_effects([f.effects[0], *refinable], fixed, sh)
            if jf0.chi_square < f.chi_square:
                f = Fit((jf0.effects[0],), jf0.chi_square, None if jf0.covariance is None else
                        jf0.covariance[: len(c.theta), : len(c.theta)], jf0.success, jf0.message,
                        tuple(jf0.effects[1:]))
        fits.append((c, f))
    return fits


def _score(fits: Sequence[tuple[Effect, Fit]], chi_cur: float, penalty: float, sh: Shared) -> list[dict[str, Any]]:
    """Each fit's chi-square improvement, likelihood-ratio p-value, BIC score and plausibility."""
    rows: list[dict[str, Any]] = []
    for _c, f in fits:
        e = f.effects[0]
        k = _n_params(e)
        delta = chi_cur - f.chi_square
        p = float(stats.chi2.sf(max(delta, 0.0), k))
        score = delta - k * penalty
        reason = KINDS[e.kind].plausibility(e, sh)
        rows.append({"effect": e, "fit": f, "delta": delta, "k": k, "p": p, "score": score, "implausible": reason})
    # a level-dependent mode must beat the same mode's linear shift on its extra parameters
    shift_chi = {r["effect"].target["mode_index"]: r["fit"].chi_square for r in rows if r["effect"].kind == "mode_shift"}
    for r in rows:
        e = r["effect"]
        if e.kind == "nonlinearity" and r["implausible"] is None:
            mi = e.target["mode_index"]
            if mi in shift_chi:
                d = shift_chi[mi] - r["fit"].chi_square
                dof = r["k"] - 2
                p_nl = float(stats.chi2.sf(max(d, 0.0), dof))
                r["p_level"] = p_nl
                if p_nl >= ALPHA_LR / max(1, len(shift_chi)):
                    r["implausible"] = f"the level dependence is not significant (p = {p_nl:.3g} against one linear shift)"
    return rows


def jointly_refinable(e: Effect) -> bool:
    """Whether the joint refinement after an acceptance moves ``e`` (a parameter error too: each
    evaluation a rebuild of the rig, issue 13)."""
    kind = KINDS[e.kind]
    return kind.refinable or (bool(getattr(kind, "jointly_refinable", False)) and "add_at" in e.data)


def _joint_fit(accepted: list[Effect], sh: Shared, max_nfev: int = 300,
               outer: int = 4) -> tuple[list[Effect], Fit, list[int]]:
    """All accepted effects refined together (physical parameters included); the refined effects in the
    accepted order, the fit (its chi-square exact at the refined values) and the positions of the moved ones.

    The parameter errors' responses are rebuilds of the rig; inside the least squares they are linearised
    together about their current values (one rebuild per parameter:
    :func:`app.engine.diagnose.physical.linearise_parameter_errors`), and the linearisation is renewed at
    the new values until they settle (Gauss-Newton in those parameters, at most ``outer`` times), so a
    joint refit costs a few rebuilds instead of one per function evaluation.
    """
    from app.engine.diagnose.physical import (
        linearise_parameter_errors,
        mark_jointly_refined,
        settle_parameter_errors,
    )

    idx = [j for j, e in enumerate(accepted) if jointly_refinable(e)]
    phys = {j for j in idx if accepted[j].kind == "parameter_error"}
    cur = settle_parameter_errors(accepted) if phys else list(accepted)
    jf = None
    for _ in range(max(1, outer) if phys else 1):
        lin = linearise_parameter_errors(cur) if phys else cur
        fixed = [e for j, e in enumerate(lin) if j not in idx]
        jf = fit_effects([lin[j] for j in idx], fixed, sh, max_nfev=max_nfev)
        moved = 0.0
        for j, e in zip(idx, jf.effects, strict=True):
            if j in phys:
                moved = max(moved, abs(float(e.theta[0]) / float(cur[j].theta[0]) - 1.0))
                cur[j] = mark_jointly_refined(cur[j].with_theta(e.theta))
            else:
                cur[j] = e
        if phys:
            cur = settle_parameter_errors(cur)
        if moved < 1e-7:
            break
    assert jf is not None
    if phys:
        chi = chi_square(sh.Gm - response_of(cur, sh), sh.sigma)
        jf = Fit(tuple(cur[j] for j in idx), chi, jf.covariance, jf.success, jf.message)
    return cur, jf, idx


def _accept(best: dict[str, Any], accepted: list[Effect], refinable: list[Effect], sh: Shared,
            cov: dict[int, np.ndarray | None]) -> tuple[list[Effect], float]:
    """Add the best candidate, then refine everything accepted jointly, physical parameters included
    (kept when it does not worsen the fit or make an effect implausible); the accepted effects and the
    new chi-square."""
    if best["fit"].others:
        moved_to = {id(old): new for old, new in zip(refinable, best["fit"].others, strict=True)}
        accepted = [moved_to.get(id(e), e) for e in accepted]
    members = best["effect"].data.get("members")
    if members:
        # a group of rig parameters fitted together: one parameter error per member, telescoped
        from app.engine.diagnose.physical import settle_parameter_errors

        accepted = settle_parameter_errors([*accepted, *members])
    else:
        accepted = [*accepted, best["effect"]]
    if [e.kind for e in accepted if jointly_refinable(e)] == ["parameter_error"] and len(accepted) == 1:
        # alone, the parameter error is already at its chi-square minimum (its own 1-D search)
        cov[0] = best["fit"].covariance
        return accepted, float(best["fit"].chi_square)
    trial, jf, idx = _joint_fit(accepted, sh)
    if jf.chi_square <= best["fit"].chi_square + 1e-9 and all(
            KINDS[e.kind].plausibility(e, sh) is None for e in trial):
        for j in range(len(accepted)):
            cov.pop(j, None)
        _store_cov(cov, idx, trial, jf)
        return trial, float(jf.chi_square)
    if not members:
        cov[len(accepted) - 1] = best["fit"].covariance
    return accepted, float(best["fit"].chi_square)


def _store_cov(cov: dict[int, np.ndarray | None], idx: list[int], accepted: list[Effect], jf: Fit) -> None:
    """Each refined effect's block of the joint covariance, by its position in ``accepted``."""
    if jf.covariance is None:
        return
    k = 0
    for j in idx:
        n = len(accepted[j].theta)
        cov[j] = jf.covariance[k : k + n, k : k + n]
        k += n


def retest(accepted: list[Effect], steps: list[Step], sh: Shared, chi_cur: float, penalty: float,
           cov: dict[int, np.ndarray | None], rejected: list[dict[str, Any]], rnd: int,
           dropped: list[dict[str, Any]] | None = None) -> tuple[list[Effect], float]:
    """Re-test every accepted effect after the joint refit: an effect whose removal (the others refitted
    without it) no longer costs a significant chi-square (likelihood ratio p >= ALPHA_LR, or a BIC
    score <= 0) is dropped, the least significant first, and the rest refitted (issue 13). A mode
    participation whose ratios are no longer significant against the same mode's plain shift becomes
    that shift."""
    for j, e in enumerate(list(accepted)):
        if e.kind != "mode_participation":
            continue
        shift = Effect("mode_shift", dict(e.target), (float(e.theta[0]), float(e.theta[1])),
                       {k: e.data[k] for k in ("lam", "Rpt", "omega_model_rad_s", "zeta_model", "pole_index",
                                               "mode_name")})
        trial, jf, idx = _joint_fit(accepted[:j] + [shift] + accepted[j + 1:], sh)
        extra = _n_params(e) - 2
        p = float(stats.chi2.sf(max(jf.chi_square - chi_cur, 0.0), extra))
        if p >= ALPHA_LR and KINDS["mode_shift"].plausibility(trial[j], sh) is None:
            rejected.append({
                "kind": e.kind, "parameters": nullable_floats(_public(e)), "score": None,
                "chi_square_improvement": nullable(jf.chi_square - chi_cur), "n_params": _n_params(e),
                "p_value": nullable(p), "round": rnd + 1,
                "reason": f"replaced by mode_shift of the same mode after the joint refit: its participation "
                          f"ratios are not significant (p = {p:.3g} on {extra} parameter(s))",
            })
            accepted = trial
            steps[j].n_params = 2
            cov.clear()
            _store_cov(cov, idx, accepted, jf)
            chi_cur = float(jf.chi_square)
    while len(accepted) > 1:
        worst = None
        for j, e in enumerate(accepted):
            others = accepted[:j] + accepted[j + 1:]
            _, jf, _ = _joint_fit(others, sh, max_nfev=100, outer=1)
            k = _n_params(e)
            delta = jf.chi_square - chi_cur
            p = float(stats.chi2.sf(max(delta, 0.0), k))
            if (p >= ALPHA_LR or delta - k * penalty <= 0) and (worst is None or p > worst[1]):
                worst = (j, p, delta, k)
        if worst is None:
            break
        j, p, delta, k = worst
        e = accepted[j]
        row = {
            "kind": e.kind, "parameters": nullable_floats(_public(e)), "score": nullable(delta - k * penalty),
            "chi_square_improvement": nullable(delta), "n_params": k, "p_value": nullable(p), "round": rnd + 1,
            "reason": (f"dropped after the joint refit: the other effects explain the data without it "
                       f"(chi-square cost of removing it {delta:.4g} on {k} parameter(s), p = {p:.3g})"),
        }
        rejected.append(row)
        if dropped is not None:
            dropped.append(row)
        accepted = accepted[:j] + accepted[j + 1:]
        del steps[j]
        accepted, jf, idx = _joint_fit(accepted, sh)
        cov.clear()
        _store_cov(cov, idx, accepted, jf)
        chi_cur = float(jf.chi_square)
    return accepted, chi_cur


def _rejected_row(r: dict[str, Any], rnd: int, M: int, reason: str | None) -> dict[str, Any]:
    e = r["effect"]
    why = r["implausible"] if r["implausible"] is not None else reason
    if why == "not significant":
        why = (f"not significant: chi-square improvement {r['delta']:.4g} on {r['k']} parameter(s), "
               f"p = {r['p']:.3g} (needs < {ALPHA_LR / M:.3g}), BIC score {r['score']:.4g}")
    # a rejected candidate's estimate and figures are nullable: null where its fit gave no
    # finite value; the reason says why it was rejected (docs/service.md)
    row = {
        "kind": e.kind, "parameters": nullable_floats(_public(e)), "score": nullable(r["score"]),
        "chi_square_improvement": nullable(r["delta"]), "n_params": int(r["k"]), "p_value": nullable(r["p"]),
        "round": rnd + 1, "reason": why,
    }
    if "p_level" in r:
        row["level_dependence_p_value"] = nullable(r["p_level"])
    return row


