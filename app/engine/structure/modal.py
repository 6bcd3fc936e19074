"""Real modal form, reduction by frequency radius, and measured-state form (seed 5.4).

The modal form of eq. (5.11) is computed by a block-diagonalising Schur method
(Bavely and Stewart 1979) rather than from eigenvectors: A is balanced, brought to
real Schur form with its diagonal blocks ordered by |lambda|, and each 1x1 or 2x2 block
is decoupled from the rest by a triangular Sylvester equation (LAPACK ``dtrsyl``).
When a block's eigenvalues sit too close to the rest (repeated or near-defective
eigenvalues) the coupling matrix grows and the next block is merged into a cluster
instead, so the transform stays well conditioned and never holds NaN; its condition
number is reported. Complex 2x2 blocks are scaled to the form [[sigma, omega],
[-omega, sigma]] of eq. (5.11).

Examples
--------
>>> import numpy as np
>>> from app.engine.core.statespace import StateSpace
>>> from app.engine.structure.modal import modal_form
>>> sys = StateSpace.from_arrays([[0, 1], [-100.0, -2.0]], [[0], [1.0]], [[1.0, 0]])
>>> mf = modal_form(sys)
>>> np.round(mf.model.A, 6).tolist()
[[-1.0, 9.949874], [-9.949874, -1.0]]
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import scipy.linalg
import scipy.linalg.lapack as lapack

from app.engine.core.errors import InvalidParameterError, NotConvergedError, UnknownChannelError
from app.engine.core.frequency import evaluator
from app.engine.core.statespace import ComplexArray, FloatArray, StateSpace

#: Largest coupling-matrix norm accepted when decoupling a block; beyond it blocks merge.
MAX_COUPLING = 1e7
METHODS = ("modal", "modal_dc", "balanced")


@dataclass(frozen=True)
class ModalForm:
    """A model in real modal form (eq. 5.11).

    Attributes
    ----------
    model
        The transformed model: A block diagonal, x_hat = T x.
    T, T_inv
        The similarity transform (A_hat = T A T^-1, B_hat = T B, C_hat = C T^-1).
    blocks
        (start, size) of each diagonal block, in order of |lambda|; size 1 (real pole),
        2 (complex pair) or more (a cluster of close eigenvalues left coupled).
    block_eigenvalues
        The eigenvalues of each block.
    condition_number
        1-norm condition number ||T||_1 ||T^-1||_1 of the transform.
    condition_number_balanced
        Condition number of the transform after the diagonal balancing of A (the part
        of T that governs round-off; the diagonal scaling itself is exact).
    """

    model: StateSpace
    T: FloatArray
    T_inv: FloatArray
    blocks: tuple[tuple[int, int], ...]
    block_eigenvalues: tuple[ComplexArray, ...] = field(repr=False)
    condition_number: float = 0.0
    condition_number_balanced: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        return {
            "blocks": [list(b) for b in self.blocks],
            "condition_number": self.condition_number,
            "condition_number_balanced": self.condition_number_balanced,
            "max_block_size": max(s for _, s in self.blocks),
        }


def _schur_blocks(T: FloatArray) -> list[tuple[int, int]]:
    n = T.shape[0]
    out = []
    i = 0
    while i < n:
        if i + 1 < n and T[i + 1, i] != 0.0:
            out.append((i, 2))
            i += 2
        else:
            out.append((i, 1))
            i += 1
    return out


def _block_key(T: FloatArray, start: int, size: int) -> float:
    """|lambda| of a 1x1 block or of a standardised 2x2 Schur block [[a, b], [c, a]]."""
    if size == 1:
        return abs(float(T[start, start]))
    a, b = T[start, start], T[start, start + 1]
    c, d = T[start + 1, start], T[start + 1, start + 1]
    return float(np.sqrt(abs(a * d - b * c)))  # |lambda|^2 = det for a complex pair


def _ordered_schur(A: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Real Schur form A = Q T Q^T with diagonal blocks in ascending |lambda| (dtrexc)."""
    T, Q = scipy.linalg.schur(A, output="real")
    pos = 0
    n = A.shape[0]
    while pos < n:
        blocks = [b for b in _schur_blocks(T) if b[0] >= pos]
        keys = [_block_key(T, s, k) for s, k in blocks]
        start, _ = blocks[int(np.argmin(keys))]
        if start != pos:
            T, Q, info = lapack.dtrexc(T, Q, start + 1, pos + 1)
            T = np.triu(T, -1)
            # info != 0: the blocks were too close to swap stably; the order stays as it is
        pos += 2 if pos + 1 < n and T[pos + 1, pos] != 0.0 else 1
    return T, Q


def modal_form(sys: StateSpace) -> ModalForm:
    """The real modal form of eq. (5.11) by block-diagonalising Schur decomposition.

    Parameters
    ----------
    sys
        Any model; A may have repeated or near-defective eigenvalues.

    Returns
    -------
    ModalForm

    Raises
    ------
    NotConvergedError
        If a triangular Sylvester solve fails in LAPACK.

    References
    ----------
    Seed chapter 5, eq. (5.11); C. Bavely and G. W. Stewart, "An algorithm for computing
    reducing subspaces by block diagonalization", SIAM J. Numer. Anal. 16 (1979).
    """
    A = sys.A
    n = sys.n_states
    Ab, (scale_vec, _perm) = scipy.linalg.matrix_balance(A, permute=False, separate=True)
    T, Q = _ordered_schur(Ab)
    S = Q.copy()  # columns: current basis for the balanced A
    Sinv = Q.T.copy()
    blocks = _schur_blocks(T)
    clusters: list[tuple[int, int]] = []
    i = 0
    while i < len(blocks):
        start = blocks[i][0]
        j = i
        while True:
            end = blocks[j][0] + blocks[j][1]
            if end >= n:
                clusters.append((start, end - start))
                i = j + 1
                break
            T11 = T[start:end, start:end]
            T22 = T[end:, end:]
            T12 = T[start:end, end:]
            X, scale, info = lapack.dtrsyl(T11, T22, -T12, isgn=-1)
            ok = info == 0 and scale == 1.0 and np.all(np.isfinite(X))
            if ok and float(np.max(np.abs(X))) <= MAX_COUPLING * max(1.0, float(np.max(np.abs(T12)))):
                # Y = [[I, X], [0, I]] decouples: Y^-1 T Y = diag(T11, T22)
                T[start:end, end:] = 0.0
                S[:, end:] += S[:, start:end] @ X
                Sinv[start:end, :] -= X @ Sinv[end:, :]
                clusters.append((start, end - start))
                i = j + 1
                break
            j += 1  # too close to the next block: merge it into this cluster
            if j >= len(blocks):
                raise NotConvergedError("block diagonalisation failed", field="A")
    # scale complex 2x2 blocks to [[sigma, omega], [-omega, sigma]]
    for start, size in clusters:
        if size != 2:
            continue
        b, c = T[start, start + 1], T[start + 1, start]
        if b * c >= 0:
            continue
        r = np.sqrt(abs(c) / abs(b))
        d = np.array([1.0, r * (1.0 if b > 0 else -1.0)])
        # T <- D^-1 T D on the block, basis S <- S D
        T[start:start + 2, start:start + 2] = T[start:start + 2, start:start + 2] * d[None, :] / d[:, None]
        S[:, start:start + 2] *= d[None, :]
        Sinv[start:start + 2, :] /= d[:, None]
    # undo balancing: A = Dg Ab Dg^-1, so A (Dg S) = (Dg S) T
    S_full = scale_vec[:, None] * S
    Sinv_full = Sinv / scale_vec[None, :]
    # A_hat is the decoupled Schur form itself (backward stable), not S^-1 A S: with the
    # rig's eigenvalues spanning 1e2..1e7 rad/s, recomputing it through the transform
    # would lose what the balancing gained
    A_hat = np.zeros((n, n))
    for start, size in clusters:
        A_hat[start:start + size, start:start + size] = T[start:start + size, start:start + size]
    model = StateSpace.from_arrays(A_hat, Sinv_full @ sys.B, sys.C @ S_full, sys.D, sys.inputs, sys.outputs,
                                   sys.units, [f"q{k + 1}" for k in range(n)])
    evs = tuple(np.linalg.eigvals(A_hat[s:s + k, s:s + k]).astype(np.complex128) for s, k in clusters)
    # 1-norm condition numbers from the explicit transform and its inverse (no SVD needed)
    return ModalForm(model, Sinv_full, S_full, tuple(clusters), evs,
                     float(np.linalg.norm(S_full, 1) * np.linalg.norm(Sinv_full, 1)),
                     float(np.linalg.norm(S, 1) * np.linalg.norm(Sinv, 1)))


@dataclass(frozen=True)
class ChannelError:
    """Relative error of one reduced channel against the full model inside the band."""

    output: str
    input: str
    max_relative: float
    rms_relative: float
    max_relative_to_peak: float

    def to_dict(self) -> dict[str, Any]:
        return {"output": self.output, "input": self.input, "max_relative": self.max_relative,
                "rms_relative": self.rms_relative, "max_relative_to_peak": self.max_relative_to_peak}


@dataclass(frozen=True)
class ErrorReport:
    """Per-channel errors |G_r - G| / |G| on a log grid over (0, band]."""

    band_rad_s: float
    n_frequencies: int
    channels: tuple[ChannelError, ...]

    def channel(self, output: str, input: str) -> ChannelError:
        for c in self.channels:
            if c.output == output and c.input == input:
                return c
        raise UnknownChannelError(f"no channel {output}/{input} in the report", field="channel")

    def to_dict(self) -> dict[str, Any]:
        return {"band_rad_s": self.band_rad_s, "n_frequencies": self.n_frequencies,
                "channels": [c.to_dict() for c in self.channels]}


@dataclass(frozen=True)
class ReductionResult:
    """A reduced model with how it was obtained and how well it matches."""

    model: StateSpace
    method: str
    radius_rad_s: float
    kept_eigenvalues: ComplexArray
    full_n_states: int
    error_report: ErrorReport
    modal_condition_number: float | None
    states_as_outputs: tuple[str, ...] | None

    def to_dict(self) -> dict[str, Any]:
        return {
            "model": self.model.to_dict(), "method": self.method, "radius_rad_s": self.radius_rad_s,
            "n_states": self.model.n_states, "full_n_states": self.full_n_states,
            "kept_eigenvalues": [[float(z.real), float(z.imag)] for z in self.kept_eigenvalues],
            "error_report": self.error_report.to_dict(),
            "modal_condition_number": self.modal_condition_number,
            "states_as_outputs": list(self.states_as_outputs) if self.states_as_outputs else None,
        }


def error_report(full: StateSpace, reduced: StateSpace, band_rad_s: float, points: int = 400,
                 field: str = "band_rad_s") -> ErrorReport:
    """Maximum and RMS relative error of each channel over a log grid up to ``band_rad_s``.

    The grid runs from band / 1000 to the band edge and includes the full model's
    lightly damped resonances inside the band, where errors are largest. A band on which
    the response overflows (a pole at s = 0 and a band of 1e-320 rad/s) is refused with
    InvalidParameterError naming ``field``.
    """
    grid = np.geomspace(band_rad_s * 1e-3, band_rad_s, points)
    poles = full.poles()
    inband = np.abs(poles.imag[(poles.imag > 0) & (np.abs(poles) <= band_rad_s)])
    grid = np.unique(np.concatenate([grid, inband]))
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        G = evaluator(full).at(grid)
        Gr = evaluator(reduced.select(list(full.outputs), list(full.inputs))).at(grid)
    if not (np.all(np.isfinite(G)) and np.all(np.isfinite(Gr))):
        # e.g. a pole at s = 0 and a band of 1e-320 rad/s: |G| overflows on the grid
        raise InvalidParameterError(
            f"the frequency response overflows on the error report's band (up to {band_rad_s:g} rad/s); "
            f"give a wider {field}", field=field)
    out = []
    for i, o in enumerate(full.outputs):
        for j, u in enumerate(full.inputs):
            g, gr = G[i, j], Gr[i, j]
            mag = np.abs(g)
            peak = float(np.max(mag))
            diff = np.abs(gr - g)
            # where the full response is exactly zero, fall back to the error relative to the
            # channel's peak (or the absolute error of an all-zero channel): always finite
            floor = 1e-15 * peak if peak > 0 else 1.0
            rel = diff / np.maximum(mag, floor)
            out.append(ChannelError(o, u, float(np.max(rel)), float(np.sqrt(np.mean(rel**2))),
                                    float(np.max(diff) / peak) if peak > 0 else float(np.max(diff))))
    return ErrorReport(float(band_rad_s), int(grid.size), tuple(out))


def measured_state_form(sys: StateSpace, outputs: Sequence[str]) -> StateSpace:
    """Transform so the states equal the named outputs (eq. 5.13): x = C_m x_R.

    Parameters
    ----------
    sys
        A model with as many states as ``outputs``. A feedthrough D (from the DC
        correction of ``modal_dc``) stays: y = x + D u.
    outputs
        Output names (``["y_a", "y_t", "dy_a", "dy_t"]``); their rows of C must form an
        invertible matrix.

    Raises
    ------
    InvalidParameterError
        Wrong count or singular C_m (``field="states_as_outputs"``).
    UnknownChannelError
        An output the model does not have.
    """
    names = list(outputs)
    if len(names) != sys.n_states:
        raise InvalidParameterError(
            f"states_as_outputs names {len(names)} outputs but the reduced model has {sys.n_states} states; "
            "they must match in number (eq. 5.13)", field="states_as_outputs")
    rows = []
    for nm in names:
        try:
            rows.append(sys.output_index(nm))
        except UnknownChannelError as exc:
            raise UnknownChannelError(exc.detail, field="states_as_outputs") from None
    Cm = sys.C[rows, :]
    cond = np.linalg.cond(Cm)
    if not np.isfinite(cond) or cond > 1e12:
        raise InvalidParameterError(
            f"the output matrix of {names} is singular (condition number {cond:.3g}); these outputs do "
            "not determine the kept states", field="states_as_outputs")
    out = sys.transform(Cm, states=names)
    C = out.C.copy()
    C[rows, :] = np.eye(len(rows))  # exact identity, as eq. (5.13) states; off by round-off only
    return StateSpace.from_arrays(out.A, out.B, C, out.D, out.inputs, out.outputs, out.units, names)


def reduce(
    sys: StateSpace,
    radius_rad_s: float = 700.0,
    method: Literal["modal", "modal_dc", "balanced"] = "modal",
    states_as_outputs: Sequence[str] | None = None,
    band_rad_s: float | None = None,
) -> ReductionResult:
    """Reduce a model to the modes inside a frequency radius (eq. 5.12), optionally in
    measured-state form (eq. 5.13).

    Parameters
    ----------
    sys
        The full model (e.g. the 186-state rig of eq. 5.9).
    radius_rad_s
        Keep the modal blocks with an eigenvalue of modulus <= radius (Fig. 5.10).
    method
        ``"modal"``: truncate the modal form; ``"modal_dc"``: truncate and add the
        static (DC) contribution of the discarded modes to D, so G_r(0) = G(0);
        ``"balanced"``: balanced truncation (python-control / SLICOT ab09ad) to the same
        order, for comparison.
    states_as_outputs
        Output names to become the states (eq. 5.13); their number must equal the kept
        order.
    band_rad_s
        Band of the error report (default: the radius).

    Returns
    -------
    ReductionResult

    Raises
    ------
    InvalidParameterError
        Non-positive radius, an unknown method, no mode inside the radius, or a
        ``modal_dc``/``balanced`` request on a model they cannot handle.
    """
    if not np.isfinite(radius_rad_s) or radius_rad_s <= 0:
        raise InvalidParameterError("radius_rad_s must be a positive number", field="radius_rad_s")
    if band_rad_s is not None and (not np.isfinite(band_rad_s) or band_rad_s <= 0):
        raise InvalidParameterError("band_rad_s must be a positive number", field="band_rad_s")
    if method not in METHODS:
        raise InvalidParameterError(f"method must be one of {list(METHODS)}, not {method!r}", field="method")
    mf = modal_form(sys)
    keep_blocks = [(s, k) for (s, k), ev in zip(mf.blocks, mf.block_eigenvalues, strict=True)
                   if float(np.min(np.abs(ev))) <= radius_rad_s]
    if not keep_blocks:
        raise InvalidParameterError(
            f"no eigenvalue lies inside {radius_rad_s:g} rad/s; the slowest is "
            f"{float(np.min(np.abs(sys.poles()))):.4g} rad/s", field="radius_rad_s")
    idx = np.concatenate([np.arange(s, s + k) for s, k in keep_blocks])
    rest = np.setdiff1d(np.arange(sys.n_states), idx)
    Am, Bm, Cm, Dm = mf.model.A, mf.model.B, mf.model.C, mf.model.D
    kept_ev = np.concatenate([mf.block_eigenvalues[mf.blocks.index(b)] for b in keep_blocks])
    cond: float | None = mf.condition_number
    if method in ("modal", "modal_dc"):
        A_r, B_r, C_r = Am[np.ix_(idx, idx)], Bm[idx], Cm[:, idx]
        D_r = Dm.copy()
        if method == "modal_dc" and rest.size:
            A22 = Am[np.ix_(rest, rest)]
            if np.linalg.cond(A22) > 1e14:
                raise InvalidParameterError("a discarded mode has a pole at 0, so there is no DC correction",
                                            field="method")
            D_r = D_r - Cm[:, rest] @ np.linalg.solve(A22, Bm[rest])
        red = StateSpace.from_arrays(A_r, B_r, C_r, D_r, sys.inputs, sys.outputs, sys.units,
                                     [f"q{k + 1}" for k in range(idx.size)])
    else:
        if not sys.is_stable():
            raise InvalidParameterError("balanced truncation needs a stable model", field="method")
        import control

        try:
            bal = control.balred(sys.to_control(), int(idx.size), method="truncate")
        except (ArithmeticError, np.linalg.LinAlgError, ValueError) as exc:  # SLICOT ab09ad refusals
            raise NotConvergedError(
                f"balanced truncation failed in SLICOT ab09ad ({str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__}); "
                "use method modal or modal_dc", field="method") from None
        red = StateSpace.from_arrays(bal.A, bal.B, bal.C, bal.D, sys.inputs, sys.outputs, sys.units)
        kept_ev = np.linalg.eigvals(red.A)
        cond = None
    if states_as_outputs:
        red = measured_state_form(red, states_as_outputs)
    report = error_report(sys, red, band_rad_s or radius_rad_s,
                          field="band_rad_s" if band_rad_s else "radius_rad_s")
    return ReductionResult(red, method, float(radius_rad_s), np.sort_complex(kept_ev), sys.n_states, report, cond,
                           tuple(states_as_outputs) if states_as_outputs else None)
