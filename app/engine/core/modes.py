"""One identity for each mode across every analysis: naming, continuation, matching.

The seed's argument is about one mode, the tool bending mode: its damping under K_D and
the b_max it sets. Every answer that names a mode takes the name from here.

Naming (a model on its own)
---------------------------
* **Rig builds**: the rig's energy-share criterion
  (:func:`app.engine.structure.rig.build_rig`): the mode with most of its strain energy
  in the tool parts is ``tool``, in the base parts ``pitching``
  (:func:`names_from_rig_kinds`; a stored rig model keeps the indices in its metadata,
  :func:`names_from_meta`).
* **Any other model with displacement outputs** ``y_t`` (tool tip) and ``y_a``
  (actuator): the output participation of each oscillating mode's rank-one residue
  ``R_k = (C v_k)(w_k^T B)``. With ``P_ik = |C_i v_k| ||w_k^T B||`` (over every input)
  and the share ``s_ik = P_ik / sum_m P_im`` of mode k in output i's residues, a
  *significant* mode (``s_ik >= SIGNIFICANT_SHARE`` at y_t or y_a) whose share is
  larger at y_t than at y_a is a ``tool`` candidate, larger at y_a a ``pitching``
  candidate. ``tool`` is the candidate with the largest share at y_t, ``pitching`` the
  one with the largest share at y_a. The confidence is the ratio margin ``s_yt / s_ya``
  (tool) or ``s_ya / s_yt`` (pitching), and the share over the runner-up candidate's
  where there is one: the smaller of the two. Below ``AMBIGUOUS_MARGIN`` the mode is
  reported with ``identity = "ambiguous"`` and the reason, not named tool or pitching.
  Every other oscillating mode is ``mode_<k>`` (k its 1-based place by natural frequency).
* **No y_t/y_a outputs**: ``mode_<k>`` by natural frequency.

Continuation (a model that changes)
-----------------------------------
A name is carried from one model to another by continuation, never by order or by
dominance:

* closed loops: ``A(t) = A_open + t (A_closed - A_open)`` for t from 0 to 1, where
  A_open is the plant beside the controller's own dynamics (:func:`closed_loop_modes`);
  adaptive steps, each step matching the eigenvalues to their secant predictions by an
  optimal assignment and accepting it only where every match is unambiguous (the
  match is nearer than half the distance to the next eigenvalue) and the eigenvectors
  agree (MAC >= ``MAC_MIN``); otherwise the step is halved (step refinement where two
  modes approach). A crossing still unresolved at the smallest step makes the modes
  involved ``ambiguous``; a mode that starts as a controller state is ``controller_<k>``
  with ``identity = "controller_state"``;
* K_D sweeps and root loci: the branches of :mod:`app.engine.stability.rootlocus` are
  continuous in the gain; :func:`locus_names` names each by the mode it passes through
  at the base gain;
* modal reductions: a kept mode's eigenvalue is the full model's (:func:`carry_names`);
* a model compared with a parent (identified, reduced or augmented):
  :func:`match_to_parent`, by natural frequency and output-shape MAC.

References
----------
Allemang, R. J. and Brown, D. L. (1982), "A correlation coefficient for modal vector
analysis", Proc. 1st IMAC (the modal assurance criterion).
Source, sections 5.2-5.4 (the pitching and tool bending modes, eq. 5.9).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import numpy.typing as npt
import scipy.optimize

from app.engine.core.errors import InvalidParameterError, NotConvergedError
from app.engine.core.threads import blas_threads

ComplexArray = npt.NDArray[np.complex128]
FloatArray = npt.NDArray[np.float64]

TOOL = "tool"
PITCHING = "pitching"
#: Outputs of the participation rule: the tool-tip and the actuator displacement.
TOOL_OUTPUT = "y_t"
BASE_OUTPUT = "y_a"
#: A mode takes part in the participation rule with at least this share at y_t or y_a.
SIGNIFICANT_SHARE = 0.05
#: Below this ratio margin a participation name is reported ambiguous.
AMBIGUOUS_MARGIN = 1.1
#: Eigenvector agreement asked between continuation steps.
MAC_MIN = 0.9
#: A continuation step's match must be nearer than this fraction of the next candidate's distance.
MATCH_RATIO = 0.5
#: A match nearer than this fraction of the next candidate's distance needs no eigenvector check.
FAR_RATIO = 0.05
#: Smallest continuation step (fraction of the path) before a crossing is declared unresolved.
MIN_STEP = 1e-9
#: Largest continuation step (fraction of the path).
MAX_STEP = 0.05
#: Largest number of continuation steps (accepted plus refused).
MAX_STEPS = 50_000
#: Relative frequency window of :func:`match_to_parent` and :func:`carry_names`.
FREQUENCY_TOLERANCE = 0.1
#: Rig energy-share kinds to mode names.
RIG_KIND_NAMES = {"tool_bending": TOOL, "pitching": PITCHING}

RULE_ENERGY = "energy_share"
RULE_PARTICIPATION = "participation"
RULE_ORDER = "frequency_order"
RULE_CONTINUATION = "continuation"
RULE_PARENT = "frequency_and_shape"
RULE_KEPT = "kept_by_reduction"


@dataclass(frozen=True)
class NamedMode:
    """One oscillating mode (the upper member of a complex pole pair) and its identity.

    Attributes
    ----------
    name
        ``"tool"``, ``"pitching"``, ``"mode_<k>"``, ``"controller_<k>"`` (a mode created
        by a controller state) or, for an unresolved name, the ``mode_<k>`` fallback.
    pole
        The eigenvalue, 1/s (Im > 0).
    identity
        ``"named"`` (the rule decided), ``"ambiguous"`` (it did not: see ``reason``) or
        ``"controller_state"``.
    rule
        How the name was decided: ``"energy_share"``, ``"participation"``,
        ``"frequency_order"``, ``"continuation"``, ``"kept_by_reduction"``,
        ``"frequency_and_shape"``.
    confidence
        The rule's margin: the participation ratio margin (>= 1), the smallest MAC along
        a continuation (0..1), the energy share; None when the rule has none.
    reason
        In words, with the numbers.
    participation
        ``{"y_t": s, "y_a": s}`` shares of the participation rule (empty otherwise).
    vector
        Unit right eigenvector in the model's states.
    outputs
        ``C v`` on the model's outputs (for shape matching), or None.
    """

    name: str
    pole: complex
    identity: str
    rule: str
    confidence: float | None
    reason: str
    participation: dict[str, float] = field(default_factory=dict)
    vector: ComplexArray | None = field(default=None, repr=False, compare=False)
    outputs: ComplexArray | None = field(default=None, repr=False, compare=False)

    @property
    def omega_n_rad_s(self) -> float:
        return float(abs(self.pole))

    @property
    def zeta(self) -> float:
        wn = abs(self.pole)
        return float(-self.pole.real / wn) if wn > 0 else 1.0

    @property
    def certain(self) -> bool:
        return self.identity == "named"

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready: name, pole, frequency, damping, identity, rule, confidence, reason."""
        return {
            "name": self.name, "pole_real": float(self.pole.real), "pole_imag": float(self.pole.imag),
            "omega_n_rad_s": self.omega_n_rad_s, "zeta": self.zeta, "identity": self.identity, "rule": self.rule,
            "confidence": None if self.confidence is None or not np.isfinite(self.confidence) else float(self.confidence),
            "reason": self.reason, "participation": {k: float(v) for k, v in self.participation.items()},
        }


@dataclass(frozen=True)
class ModeSet:
    """The named oscillating modes of one model, by natural frequency.

    ``output_names`` label the rows of each mode's ``outputs``; ``n_states`` is the
    dimension of the eigenvectors.
    """

    modes: tuple[NamedMode, ...]
    output_names: tuple[str, ...] = ()
    n_states: int = 0

    def get(self, name: str) -> NamedMode | None:
        """The mode of that name, or None (an ambiguous mode is not returned by its hoped-for name)."""
        return next((m for m in self.modes if m.name == name), None)

    def nearest(self, omega_rad_s: float) -> NamedMode | None:
        """The mode whose natural frequency is nearest ``omega_rad_s`` (None when there is none)."""
        if not self.modes:
            return None
        return min(self.modes, key=lambda m: abs(m.omega_n_rad_s - omega_rad_s))

    def name_of(self, pole: complex, rtol: float = 1e-6) -> NamedMode | None:
        """The mode at this pole (either member of the pair), or None."""
        for m in self.modes:
            if min(abs(m.pole - pole), abs(np.conj(m.pole) - pole)) <= rtol * max(abs(pole), 1.0):
                return m
        return None

    def to_list(self) -> list[dict[str, Any]]:
        return [m.to_dict() for m in self.modes]


# --------------------------------------------------------------------------- eigen data


def _eig(A: npt.ArrayLike) -> tuple[ComplexArray, ComplexArray]:
    A = np.asarray(A, dtype=np.float64)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise InvalidParameterError(f"A must be square, got shape {A.shape}", field="A")
    if not np.all(np.isfinite(A)):
        raise InvalidParameterError("A has entries that are not finite", field="A")
    with blas_threads():  # one thread: several times faster for these sizes on a shared machine
        lam, V = np.linalg.eig(A)
    V = V / np.linalg.norm(V, axis=0, keepdims=True)
    return lam.astype(np.complex128), V.astype(np.complex128)


def _oscillating(lam: ComplexArray) -> npt.NDArray[np.int64]:
    """Indices of the upper members of complex pairs (Im > 1e-9 max |lambda|), by |lambda|."""
    scale = max(float(np.max(np.abs(lam))) if lam.size else 1.0, 1.0)
    osc = np.flatnonzero(lam.imag > 1e-9 * scale)
    return osc[np.argsort(np.abs(lam[osc]), kind="stable")]


def mac(u: ComplexArray, v: ComplexArray) -> float:
    """Modal assurance criterion |u^H v|^2 / (|u|^2 |v|^2), 0..1 (Allemang and Brown 1982)."""
    nu, nv = float(np.vdot(u, u).real), float(np.vdot(v, v).real)
    if nu == 0.0 or nv == 0.0:
        return 0.0
    return float(abs(np.vdot(u, v)) ** 2 / (nu * nv))


def _mac_matrix(U: ComplexArray, V: ComplexArray) -> FloatArray:
    G = U.conj().T @ V
    nu = np.sum(np.abs(U) ** 2, axis=0)
    nv = np.sum(np.abs(V) ** 2, axis=0)
    out: FloatArray = np.abs(G) ** 2 / np.maximum(np.outer(nu, nv), 1e-300)
    return out


# --------------------------------------------------------------------------- naming


def _ordered_name(k: int) -> str:
    return f"mode_{k}"


def name_by_participation(
    A: npt.ArrayLike, B: npt.ArrayLike, outputs: Mapping[str, npt.ArrayLike],
    tool_output: str = TOOL_OUTPUT, base_output: str = BASE_OUTPUT,
) -> ModeSet:
    """Name the oscillating modes of ``(A, B, C)`` by the channels they drive.

    Parameters
    ----------
    A, B
        State matrix (n, n) and every input column (n, m).
    outputs
        Output rows by name, each shape (n,); ``tool_output`` and ``base_output``
        (displacements) decide the rule; without both every mode is ``mode_<k>``.
    tool_output, base_output
        The tool-tip and actuator displacement outputs (``"y_t"``, ``"y_a"``).

    Returns
    -------
    ModeSet
        ``tool`` and ``pitching`` by the participation rule (module docstring), with the
        shares and the ratio margin as confidence; ambiguous below ``AMBIGUOUS_MARGIN``.
    """
    lam, V = _eig(A)
    Bm = np.atleast_2d(np.asarray(B, dtype=np.float64))
    if Bm.shape[0] != lam.size:
        raise InvalidParameterError(f"B has {Bm.shape[0]} rows for {lam.size} states", field="B")
    names = tuple(outputs)
    C = np.array([np.asarray(outputs[k], dtype=np.float64).reshape(-1) for k in names]).reshape(len(names), lam.size)
    osc = _oscillating(lam)
    # left eigenvectors: the rows of V^-1 (the rank-one residue (C v_k)(w_k^T B))
    with blas_threads():
        try:
            W = np.linalg.inv(V)
        except np.linalg.LinAlgError:
            W = np.linalg.pinv(V)
    Y = C @ V[:, osc]
    Uin = np.linalg.norm(W[osc] @ Bm, axis=1)
    base = [NamedMode(_ordered_name(k + 1), complex(lam[j]), "named", RULE_ORDER, None,
                      f"oscillating mode {k + 1} by natural frequency", {}, V[:, j], Y[:, k])
            for k, j in enumerate(osc)]
    if tool_output not in names or base_output not in names or osc.size == 0:
        return ModeSet(tuple(base), names, lam.size)
    it, ia = names.index(tool_output), names.index(base_output)
    P = np.abs(Y[[it, ia], :]) * Uin[None, :]
    tot = np.sum(P, axis=1, keepdims=True)
    S = P / np.where(tot > 0, tot, 1.0)
    s_t, s_a = S[0], S[1]
    significant = (s_t >= SIGNIFICANT_SHARE) | (s_a >= SIGNIFICANT_SHARE)
    out = list(base)
    for name, mine, other in ((TOOL, s_t, s_a), (PITCHING, s_a, s_t)):
        cand = np.flatnonzero(significant & (mine > other))
        if cand.size == 0:
            continue
        order = cand[np.argsort(-mine[cand], kind="stable")]
        k = int(order[0])
        ratio = float(mine[k] / other[k]) if other[k] > 0 else float("inf")
        runner = float(mine[k] / mine[order[1]]) if order.size > 1 else float("inf")
        conf = min(ratio, runner)
        where = tool_output if name == TOOL else base_output
        vs = base_output if name == TOOL else tool_output
        share = {tool_output: float(s_t[k]), base_output: float(s_a[k])}
        detail = (f"share of the residues {mine[k]:.3g} at {where} against {other[k]:.3g} at {vs} "
                  f"(ratio {ratio:.3g})" + (f", {runner:.3g} x the next candidate's" if order.size > 1 else ""))
        if conf < AMBIGUOUS_MARGIN:
            out[k] = replace(out[k], identity="ambiguous", rule=RULE_PARTICIPATION, confidence=conf,
                             reason=f"could be {name}: {detail}, margin below {AMBIGUOUS_MARGIN:g}",
                             participation=share)
        else:
            out[k] = replace(out[k], name=name, rule=RULE_PARTICIPATION, confidence=conf,
                             reason=f"{name}: {detail}", participation=share)
    for k in range(len(out)):
        if out[k].rule == RULE_ORDER:
            out[k] = replace(out[k], participation={tool_output: float(s_t[k]), base_output: float(s_a[k])})
    return ModeSet(tuple(out), names, lam.size)


def names_from_indices(
    A: npt.ArrayLike, C: npt.ArrayLike | None, output_names: Sequence[str],
    indices: Mapping[str, int | None], rule: str = RULE_ENERGY, reason: str = "", confidence: Mapping[str, float] | None = None,
) -> ModeSet:
    """Name modes by their 1-based place among the oscillating poles sorted by |p|.

    The rig build's stored ``tool_mode_index``/``pitching_mode_index`` use exactly this
    order (:func:`app.engine.structure.rig.build_rig`).

    Raises
    ------
    InvalidParameterError
        An index the model does not have (``field="mode"``).
    """
    lam, V = _eig(A)
    osc = _oscillating(lam)
    Cm = None if C is None else np.atleast_2d(np.asarray(C, dtype=np.float64))
    modes = []
    for k, j in enumerate(osc):
        y = None if Cm is None else Cm @ V[:, j]
        modes.append(NamedMode(_ordered_name(k + 1), complex(lam[j]), "named", RULE_ORDER, None,
                               f"oscillating mode {k + 1} by natural frequency", {}, V[:, j], y))
    for name, index in indices.items():
        if index is None:
            continue
        if isinstance(index, bool) or not isinstance(index, int) or not 1 <= index <= osc.size:
            raise InvalidParameterError(f"{name} mode index {index!r}: the model has {osc.size} oscillating modes",
                                        field="mode")
        conf = None if confidence is None else confidence.get(name)
        modes[index - 1] = replace(modes[index - 1], name=name, rule=rule, confidence=conf,
                                   reason=reason or f"{name}: mode {index} by the rig's energy-share criterion")
    return ModeSet(tuple(modes), tuple(output_names), lam.size)


def names_from_rig_kinds(A: npt.ArrayLike, C: npt.ArrayLike | None, output_names: Sequence[str],
                         rig_modes: Sequence[Any]) -> ModeSet:
    """Names of a rig build: each ``Mode.kind`` (``tool_bending``, ``pitching``) with its energy share.

    ``rig_modes`` are :class:`app.engine.structure.rig.Mode` (``index``, ``kind``,
    ``base_energy_share``, ``tool_energy_share``).
    """
    idx: dict[str, int | None] = {}
    conf: dict[str, float] = {}
    for m in rig_modes:
        name = RIG_KIND_NAMES.get(m.kind)
        if name is not None:
            idx[name] = int(m.index)
            conf[name] = float(m.tool_energy_share if name == TOOL else m.base_energy_share)
    ms = names_from_indices(A, C, output_names, idx, confidence=conf)
    modes = tuple(replace(m, reason=f"{m.name}: strain-energy share {m.confidence:.3g} in the rig's "
                          f"{'tool' if m.name == TOOL else 'base'} parts") if m.rule == RULE_ENERGY else m
                  for m in ms.modes)
    return replace(ms, modes=modes)


def names_for_model(
    A: npt.ArrayLike, B: npt.ArrayLike, C: npt.ArrayLike, output_names: Sequence[str],
    meta: Mapping[str, Any] | None = None,
) -> ModeSet:
    """The names of a stored model: the rig build's indices when its metadata has them
    (``tool_mode_index``, ``pitching_mode_index``), else the participation rule."""
    meta = meta or {}
    Cm = np.atleast_2d(np.asarray(C, dtype=np.float64))
    if meta.get("tool_mode_index") is not None or meta.get("pitching_mode_index") is not None:
        return names_from_indices(A, Cm, output_names, {TOOL: meta.get("tool_mode_index"),
                                                        PITCHING: meta.get("pitching_mode_index")})
    return name_by_participation(A, B, {n: Cm[i] for i, n in enumerate(output_names)})


# --------------------------------------------------------------------------- continuation


@dataclass(frozen=True)
class Continuation:
    """The named modes at the end of a homotopy, and how the path went.

    Attributes
    ----------
    modes
        The end model's oscillating modes, named by continuation.
    steps, refused_steps
        Accepted steps, and steps halved because a match was ambiguous or a MAC low.
    min_mac
        Smallest eigenvector MAC of an accepted match along the path.
    unresolved
        ``(t, names)`` where two differently named modes could not be told apart at the
        smallest step.
    """

    modes: ModeSet
    steps: int
    refused_steps: int
    min_mac: float
    unresolved: tuple[tuple[float, tuple[str, ...]], ...] = ()


def _tags_at_start(lam: ComplexArray, V: ComplexArray, start: ModeSet, n_named: int) -> list[tuple[str, int]]:
    """Per eigenvalue of A(0): (name, +1 upper / -1 lower member) of a named mode,
    ("controller_state", k) for an eigenvector living in the added states, else ("real", k)."""
    tags: list[tuple[str, int] | None] = [None] * lam.size
    for m in start.modes:
        d = np.abs(lam - m.pole)
        j = int(np.argmin(d))
        if d[j] > 1e-6 * max(abs(m.pole), 1.0):
            raise InvalidParameterError(f"the {m.name} mode {m.pole:.6g} is not a pole of the start model", field="modes")
        jc = int(np.argmin(np.abs(lam - np.conj(m.pole))))
        tags[j] = (m.name, 1)
        if jc != j:
            tags[jc] = (m.name, -1)
    extra = np.sum(np.abs(V[n_named:, :]) ** 2, axis=0)
    k_ctrl = k_real = 0
    out: list[tuple[str, int]] = []
    for j, t in enumerate(tags):
        if t is None:
            if n_named < lam.size and extra[j] > 0.5:
                k_ctrl += 1
                t = ("controller_state", k_ctrl)
            else:
                k_real += 1
                t = ("real", k_real)
        out.append(t)
    return out


def _base(tag: tuple[str, int]) -> str:
    return tag[0]


def _assign(pred: ComplexArray, lam: ComplexArray, Vp: ComplexArray, V: ComplexArray, tags: list[tuple[str, int]]
            ) -> tuple[npt.NDArray[np.int64], FloatArray, npt.NDArray[np.bool_], npt.NDArray[np.bool_],
                       npt.NDArray[np.int64]]:
    """Optimal assignment of the new eigenvalues to the predictions; per prediction the
    MAC of the match and whether the match is unambiguous: nearer than ``MATCH_RATIO``
    of the distance to the nearest new eigenvalue taken by a differently named mode
    (the conjugate of the same mode, or another real pole, is no identity question)."""
    D = np.abs(pred[:, None] - lam[None, :])
    scale = max(float(np.max(np.abs(lam))), 1.0)
    M = _mac_matrix(Vp, V)
    cost = D / scale + 1e-3 * (1.0 - M)
    rows, cols = scipy.optimize.linear_sum_assignment(cost)
    n = lam.size
    perm = np.empty(n, dtype=np.int64)
    perm[rows] = cols
    owner = np.empty(n, dtype=np.int64)
    owner[perm] = np.arange(n)
    base = np.array([_base(t) for t in tags], dtype=object)
    same = base[:, None] == base[owner][None, :]
    macs = M[np.arange(n), perm]
    d_match = D[np.arange(n), perm]
    D2 = np.where(same, np.inf, D)
    d_next = np.min(D2, axis=1) if n > 1 else np.full(n, np.inf)
    clear = d_match <= MATCH_RATIO * d_next
    # the eigenvectors must agree where another mode is near; far from every other mode
    # (a pair meeting its own conjugate on the real axis) the eigenvalue alone decides
    far = d_match <= FAR_RATIO * d_next
    # the differently named mode whose new eigenvalue is the nearest competitor
    rival = owner[np.argmin(D2, axis=1)] if n > 1 else np.arange(n)
    return perm, macs, clear, far, rival


def continue_modes(
    A0: npt.ArrayLike, A1: npt.ArrayLike, start: ModeSet, t_end: float = 1.0, what: str = "the controller",
    radius_rad_s: float | None = None,
) -> Continuation:
    """Carry the names of ``start`` along ``A(t) = A0 + t A1``, t from 0 to ``t_end``.

    Parameters
    ----------
    A0
        Shape (n, n); its first ``start.n_states`` states are the named model's (the
        poles of ``start`` are eigenvalues of A0), any further states are added ones
        (a controller's).
    A1
        Shape (n, n), the change (the feedback).
    start
        The named modes at t = 0.
    t_end
        Where the path ends.
    what
        Words for the change, in the reasons (``"the controller"``, ``"K_D"``).
    radius_rad_s
        Only eigenvalues within this modulus are held to the matching checks (a large
        model's fast modes are followed but do not refine the steps); None: all.

    Returns
    -------
    Continuation
        The end model's modes named by the modes they continue; ambiguous where a
        crossing of two differently named modes stayed unresolved at ``MIN_STEP``, or
        where a named pair became overdamped; ``controller_<k>`` where a complex pair
        grew from added states; ``mode_<k>`` of the end model where it grew from real
        poles.

    Raises
    ------
    InvalidParameterError
        A0 and A1 of different shapes, a negative ``t_end``, or a start pole that is not
        an eigenvalue of A0.
    NotConvergedError
        The path needed more than ``MAX_STEPS`` steps.
    """
    A0 = np.asarray(A0, dtype=np.float64)
    A1 = np.asarray(A1, dtype=np.float64)
    if A0.shape != A1.shape:
        raise InvalidParameterError(f"A0 {A0.shape} and A1 {A1.shape} differ in shape", field="A1")
    if not np.isfinite(t_end) or t_end < 0:
        raise InvalidParameterError(f"the path must end at t >= 0, not {t_end!r}", field="t_end")
    # many small dense eigenvalue solves: one BLAS thread is far faster on a loaded machine
    with blas_threads():
        return _continue(A0, A1, start, t_end, what, radius_rad_s)


def _continue(A0: FloatArray, A1: FloatArray, start: ModeSet, t_end: float, what: str,
              radius_rad_s: float | None) -> Continuation:
    def watched(lam: ComplexArray) -> npt.NDArray[np.bool_]:
        if radius_rad_s is None:
            return np.ones(lam.size, dtype=bool)
        return np.asarray(np.abs(lam) <= radius_rad_s)

    lam, V = _eig(A0)
    tags = _tags_at_start(lam, V, start, start.n_states or A0.shape[0])
    named = np.array([tg[0] in {m.name for m in start.modes} for tg in tags])
    t, h = 0.0, MAX_STEP * t_end
    lam_prev, h_prev = lam.copy(), 0.0
    steps = refused = 0
    min_mac = 1.0
    mac_path = np.ones(lam.size)
    unresolved: list[tuple[float, tuple[str, ...]]] = []
    while t < t_end and steps + refused < MAX_STEPS:
        tn = min(t + h, t_end)
        ln, Vn = _eig(A0 + tn * A1)
        pred = lam + (lam - lam_prev) * ((tn - t) / h_prev) if h_prev > 0 else lam
        perm, macs, clear, far, rival = _assign(pred, ln, V, Vn, tags)
        ok = clear & ((macs >= MAC_MIN) | ~named | far) | ~watched(lam)
        if not np.all(ok) and (tn - t) > MIN_STEP * t_end:
            refused += 1
            h = (tn - t) / 2.0
            continue
        if not np.all(ok):
            # each failing match and the differently named mode it could not be told from
            bad = {tags[i][0] for i in np.flatnonzero(~ok)} | {tags[int(rival[i])][0] for i in np.flatnonzero(~ok)}
            unresolved.append((tn, tuple(sorted(bad))))
        mac_path = np.minimum(mac_path, macs)
        if np.any(named):
            min_mac = min(min_mac, float(np.min(macs[named])))
        lam_prev, h_prev = lam, tn - t
        lam = ln[perm]
        V = Vn[:, perm]
        t = tn
        steps += 1
        h = min(2.0 * h_prev, MAX_STEP * t_end)
    if t < t_end:
        raise NotConvergedError(f"the mode continuation under {what} did not reach the end in {MAX_STEPS} steps "
                                f"(stopped at t = {t:.6g})", field="modes")
    modes = _end_modes(lam, V, tags, start, unresolved, mac_path, what, steps)
    return Continuation(modes, steps, refused, min_mac, tuple(unresolved))


def _end_modes(lam: ComplexArray, V: ComplexArray, tags: list[tuple[str, int]], start: ModeSet,
               unresolved: list[tuple[float, tuple[str, ...]]], mac_path: FloatArray, what: str, steps: int) -> ModeSet:
    osc = _oscillating(lam)
    lost = {n for _, names in unresolved for n in names}
    by_name = {m.name: m for m in start.modes}
    out: list[NamedMode] = []
    seen: set[str] = set()
    for k, j in enumerate(osc):
        name, sign = tags[j]
        jc = int(np.argmin(np.abs(lam - np.conj(lam[j]))))
        partner = tags[jc][0] if jc != j else name
        p = complex(lam[j])
        min_mac = float(min(mac_path[j], mac_path[jc]))
        if name in by_name and partner == name:
            src = by_name[name]
            if name in lost:
                out.append(NamedMode(_ordered_name(k + 1), p, "ambiguous", RULE_CONTINUATION, min_mac,
                                     f"could be the continuation of {name} ({src.omega_n_rad_s:.6g} rad/s): it crossed "
                                     f"another named mode where the continuation could not tell them apart",
                                     vector=V[:, j]))
            else:
                seen.add(name)
                ident = src.identity if src.identity != "named" else "named"
                out.append(NamedMode(name, p, ident, RULE_CONTINUATION, min_mac,
                                     f"the continuation of the {name} mode at {src.omega_n_rad_s:.6g} rad/s "
                                     f"({src.rule}) under {what} ({steps} steps, smallest MAC {min_mac:.3g})",
                                     vector=V[:, j]))
        elif name == "controller_state" and partner == "controller_state":
            out.append(NamedMode(f"controller_{k + 1}", p, "controller_state", RULE_CONTINUATION, None,
                                 f"created by {what}: it continues controller states, not a mode of the plant",
                                 vector=V[:, j]))
        else:
            out.append(NamedMode(_ordered_name(k + 1), p, "ambiguous", RULE_CONTINUATION, None,
                                 f"grew under {what} from a pair of poles that were not one mode "
                                 f"({name} and {partner})", vector=V[:, j]))
    # a named pair that ends as two real poles: say so with its slower member
    for m in start.modes:
        if m.name in seen or m.name in lost or not m.name.startswith((TOOL, PITCHING)):
            continue
        members = [j for j, tg in enumerate(tags) if tg[0] == m.name]
        if members and all(abs(lam[j].imag) <= 1e-9 * max(float(np.max(np.abs(lam))), 1.0) for j in members):
            j = max(members, key=lambda i: lam[i].real)
            out.append(NamedMode(m.name, complex(lam[j]), "ambiguous", RULE_CONTINUATION, float(mac_path[j]),
                                 f"the {m.name} mode became overdamped under {what} (two real poles, the slower "
                                 f"at {lam[j].real:.6g} 1/s)", vector=V[:, j]))
    out.sort(key=lambda m: (m.omega_n_rad_s, m.name))
    return ModeSet(tuple(out), start.output_names, lam.size)


def closed_loop_modes(A_plant: npt.ArrayLike, A_closed: npt.ArrayLike, start: ModeSet,
                      what: str = "the controller") -> Continuation:
    """Names of a closed loop's modes, by the homotopy from the open loop.

    ``A_closed`` is (n + n_k) square with the plant's n states first (a controller's
    n_k states after them). The path is ``A(t) = A_open + t (A_closed - A_open)`` with
    ``A_open = blkdiag(A_plant, A_closed[n:, n:])``: at t = 0 the plant and the
    controller's own dynamics side by side, at t = 1 the closed loop.
    """
    Ap = np.asarray(A_plant, dtype=np.float64)
    Ac = np.asarray(A_closed, dtype=np.float64)
    n = Ap.shape[0]
    if Ac.shape[0] < n or Ac.shape[0] != Ac.shape[1]:
        raise InvalidParameterError(f"the closed loop {Ac.shape} must be square with at least the plant's {n} states",
                                    field="A_closed")
    A0 = np.zeros_like(Ac)
    A0[:n, :n] = Ap
    A0[n:, n:] = Ac[n:, n:]
    return continue_modes(A0, Ac - A0, replace(start, n_states=n), 1.0, what)


# --------------------------------------------------------------------------- other models


def locus_names(branch_poles_at_base: ComplexArray, start: ModeSet) -> tuple[str | None, ...]:
    """Per root-locus branch, the name of the mode it passes through at the base gain
    (both members of a pair get the name), or None. The branches are continuous in the
    gain (:mod:`app.engine.stability.rootlocus`), so the name holds along each."""
    row = np.asarray(branch_poles_at_base, dtype=np.complex128)
    names: list[str | None] = [None] * row.size
    for m in start.modes:
        for p in (m.pole, np.conj(m.pole)):
            j = int(np.argmin(np.abs(row - p)))
            if abs(row[j] - p) <= 1e-6 * max(abs(p), 1.0):
                names[j] = m.name
    return tuple(names)


def carry_names(parent: ModeSet, A_child: npt.ArrayLike, C_child: npt.ArrayLike | None = None,
                rtol: float = 1e-6, rule: str = RULE_KEPT) -> ModeSet:
    """Names of a model whose modes are a subset of the parent's (a modal reduction keeps
    eigenvalues exactly): a child mode at a parent's pole (within ``rtol``) keeps its
    name; any other is ``mode_<k>`` of the child, ambiguous."""
    lam, V = _eig(A_child)
    osc = _oscillating(lam)
    Cm = None if C_child is None else np.atleast_2d(np.asarray(C_child, dtype=np.float64))
    out = []
    for k, j in enumerate(osc):
        p = complex(lam[j])
        y = None if Cm is None else Cm @ V[:, j]
        m = parent.name_of(p, rtol)
        if m is None:
            out.append(NamedMode(_ordered_name(k + 1), p, "ambiguous", rule, None,
                                 "no mode of the parent at this pole", vector=V[:, j], outputs=y))
        else:
            out.append(NamedMode(m.name, p, m.identity, rule, m.confidence,
                                 f"kept from the parent model ({m.rule}: {m.reason})", dict(m.participation),
                                 V[:, j], y))
    return ModeSet(tuple(out), parent.output_names, lam.size)


def match_to_parent(parent: ModeSet, A_child: npt.ArrayLike, C_child: npt.ArrayLike,
                    child_outputs: Sequence[str], tolerance: float = FREQUENCY_TOLERANCE) -> ModeSet:
    """Names of a model compared with a parent (identified from its response, reduced,
    augmented): each parent mode goes to the child mode within ``tolerance`` (relative)
    in natural frequency with the best output-shape MAC on the outputs both share, by an
    optimal assignment. A child mode matched to nothing is ``mode_<k>``; a match whose
    MAC is below ``MAC_MIN`` or whose runner-up is as good is ambiguous."""
    lam, V = _eig(A_child)
    osc = _oscillating(lam)
    Cm = np.atleast_2d(np.asarray(C_child, dtype=np.float64))
    shared = [n for n in child_outputs if n in parent.output_names]
    ic = [list(child_outputs).index(n) for n in shared]
    ip = [parent.output_names.index(n) for n in shared]
    Y = Cm[ic] @ V[:, osc] if shared else np.zeros((0, osc.size), dtype=np.complex128)
    out = [NamedMode(_ordered_name(k + 1), complex(lam[j]), "ambiguous", RULE_PARENT, None,
                     "no mode of the parent within the frequency window", vector=V[:, j], outputs=Cm @ V[:, j])
           for k, j in enumerate(osc)]
    pm = [m for m in parent.modes if m.outputs is not None]
    if not pm or osc.size == 0:
        return ModeSet(tuple(out), tuple(child_outputs), lam.size)
    wc = np.abs(lam[osc])
    cost = np.full((len(pm), osc.size), 1e6)
    macs = np.zeros((len(pm), osc.size))
    for a, m in enumerate(pm):
        yp = np.asarray(m.outputs)[ip]
        for k in range(osc.size):
            rel = abs(wc[k] - m.omega_n_rad_s) / m.omega_n_rad_s
            macs[a, k] = mac(yp, Y[:, k]) if shared else 0.0
            if rel <= tolerance:
                cost[a, k] = rel / tolerance + (1.0 - macs[a, k])
    rows, cols = scipy.optimize.linear_sum_assignment(cost)
    for a, k in zip(rows, cols, strict=True):
        if cost[a, k] >= 1e6:
            continue
        m = pm[a]
        others = np.delete(cost[a], k)
        close = others.size and float(np.min(others)) < 1e6 and float(np.min(others)) - cost[a, k] < 0.1
        rel = abs(wc[k] - m.omega_n_rad_s) / m.omega_n_rad_s
        text = (f"the parent's {m.name} mode at {m.omega_n_rad_s:.6g} rad/s: frequency within {rel:.3g} "
                f"(relative), output-shape MAC {macs[a, k]:.3g} on {list(shared)}")
        if macs[a, k] < MAC_MIN or close:
            out[k] = replace(out[k], reason=f"could be {text}; " + (
                "the shape disagrees" if macs[a, k] < MAC_MIN else "another mode matches about as well"),
                confidence=float(macs[a, k]))
        else:
            out[k] = replace(out[k], name=m.name, identity=m.identity, confidence=float(macs[a, k]), reason=text,
                             participation=dict(m.participation))
    return ModeSet(tuple(out), tuple(child_outputs), lam.size)


def plant_outputs(y_names: Sequence[str], C2: npt.ArrayLike, tool_row: npt.ArrayLike | None = None
                  ) -> dict[str, FloatArray]:
    """Output rows by name for the participation rule: the measured outputs, and the
    cutting channel's output (the tool-tip displacement) as ``y_t`` when not measured."""
    C = np.atleast_2d(np.asarray(C2, dtype=np.float64))
    out = {str(n): C[i] for i, n in enumerate(y_names)}
    if TOOL_OUTPUT not in out and tool_row is not None:
        out[TOOL_OUTPUT] = np.asarray(tool_row, dtype=np.float64).reshape(-1)
    return out


def _brief(m: NamedMode | None) -> dict[str, Any] | None:
    if m is None:
        return None
    d = m.to_dict()
    return {k: d[k] for k in ("name", "omega_n_rad_s", "zeta", "identity", "rule", "confidence", "reason")}


def cutting_mode_metrics(open_loop: ModeSet, A_plant: npt.ArrayLike, A_closed: npt.ArrayLike,
                         chatter_frequency_rad_s: float | None) -> dict[str, Any]:
    """The named-mode figures of a designed closed loop.

    * ``tool_mode_zeta``, ``tool_mode_frequency_rad_s``: the closed-loop continuation of
      the open-loop ``tool`` mode (:func:`closed_loop_modes`); None when the open loop
      has no tool mode or its continuation is ambiguous (``tool_mode`` says why);
    * ``pitching_mode_zeta``, ``pitching_mode_frequency_rad_s``: likewise;
    * ``limiting_mode``: the closed-loop mode nearest the chatter frequency (the one
      that sets b_max), with its name and identity, and its distance in rad/s;
    * ``modes``: every closed-loop oscillating mode with its name and identity.
    """
    cont = closed_loop_modes(A_plant, A_closed, open_loop)
    cl = cont.modes
    out: dict[str, Any] = {}
    for name in (TOOL, PITCHING):
        m = cl.get(name)
        good = m is not None and m.identity == "named"
        out[f"{name}_mode_zeta"] = m.zeta if good and m is not None else None
        out[f"{name}_mode_frequency_rad_s"] = m.omega_n_rad_s if good and m is not None else None
        if m is None:
            src = open_loop.get(name)
            why = (f"the open loop has no {name} mode by its rule" if src is None else
                   f"the {name} mode's continuation ended ambiguous")
            amb = [x for x in cl.modes if x.identity == "ambiguous" and name in x.reason]
            out[f"{name}_mode"] = _brief(amb[0]) if amb else {"name": None, "identity": "ambiguous", "reason": why}
        else:
            out[f"{name}_mode"] = _brief(m)
    lim = cl.nearest(float(chatter_frequency_rad_s)) if chatter_frequency_rad_s is not None else None
    if lim is not None:
        b = _brief(lim)
        assert b is not None and chatter_frequency_rad_s is not None
        b["distance_rad_s"] = float(abs(lim.omega_n_rad_s - chatter_frequency_rad_s))
        out["limiting_mode"] = b
    else:
        out["limiting_mode"] = None
    out["modes"] = [_brief(m) for m in cl.modes]
    return out


def model_modes(A: npt.ArrayLike, B: npt.ArrayLike, C: npt.ArrayLike, outputs: Sequence[str],
                meta: Mapping[str, Any] | None = None, parent: tuple[Any, ...] | None = None) -> ModeSet:
    """The names of a stored model: matched to its parent's names by frequency and shape
    when it has a parent (``parent = (A, B, C, outputs, meta)``: a reduced, augmented or
    identified model), else :func:`names_for_model`."""
    if parent is not None:
        pA, pB, pC, pout, pmeta = parent
        return match_to_parent(names_for_model(pA, pB, pC, pout, pmeta), A, C, outputs)
    return names_for_model(A, B, C, outputs, meta)


def name_poles(poles: Sequence[Mapping[str, Any]], modes: ModeSet) -> dict[str, Any]:
    """A poles table with names: each pole gets ``mode`` (the name of its pair, None for
    a real pole or an unnamed pair) and ``identity``; plus ``modes`` (the named modes with
    rule, confidence and reason) and ``mode_rules``."""
    rows = []
    for p in poles:
        m = modes.name_of(complex(float(p["real"]), float(p["imag"])), 1e-6)
        rows.append({**p, "mode": None if m is None else m.name, "identity": None if m is None else m.identity})
    return {"poles": rows, **mode_table(modes)}


def mode_table(modes: ModeSet) -> dict[str, Any]:
    """The named modes of an answer: ``modes`` (the list) and ``mode_rules`` (each rule in words)."""
    return {
        "modes": modes.to_list(),
        "mode_rules": {
            RULE_ENERGY: "rig build: strain-energy share in the tool or base parts",
            RULE_PARTICIPATION: (f"residue share larger at {TOOL_OUTPUT} than {BASE_OUTPUT} is tool, larger at "
                                 f"{BASE_OUTPUT} is pitching; confidence = the ratio margin, ambiguous below "
                                 f"{AMBIGUOUS_MARGIN:g}"),
            RULE_ORDER: "no y_t/y_a outputs (or not a tool/pitching candidate): mode_<k> by natural frequency",
            RULE_PARENT: (f"matched to the parent model's mode within {FREQUENCY_TOLERANCE:g} (relative) in natural "
                          f"frequency with the best output-shape MAC (at least {MAC_MIN:g})"),
            RULE_CONTINUATION: ("carried along a homotopy of the model (eigenvalue continuation with eigenvector MAC "
                                f">= {MAC_MIN:g} between steps, steps halved where modes approach)"),
        },
    }


__all__ = [
    "AMBIGUOUS_MARGIN",
    "PITCHING",
    "TOOL",
    "Continuation",
    "ModeSet",
    "NamedMode",
    "carry_names",
    "closed_loop_modes",
    "continue_modes",
    "cutting_mode_metrics",
    "locus_names",
    "mac",
    "match_to_parent",
    "mode_table",
    "model_modes",
    "name_poles",
    "name_by_participation",
    "names_for_model",
    "names_from_indices",
    "names_from_rig_kinds",
    "plant_outputs",
]
