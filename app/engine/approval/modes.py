"""Which pole pair of a model is "the tool mode": the approval checks' one lookup.

:func:`find_mode` takes the name from the engine's mode identity
(:mod:`app.engine.core.modes`, docs/modes.md), the same names every other answer uses:

1. **A model built from a rig** (``POST /api/v1/rigs/{id}/build``) carries
   ``meta.tool_mode_index`` and ``meta.pitching_mode_index``: the 1-based index, among
   the oscillatory poles (imaginary part > 1e-9 max |p|) sorted by natural frequency,
   of the mode whose strain energy lies mostly in the rig's tool (or base) parts
   (:func:`app.engine.structure.rig.build_rig`, the mode criterion's energy share).
2. **Any other model**: the participation rule of
   :func:`app.engine.core.modes.name_by_participation` (the mode whose residue share is
   larger at ``y_t`` than at ``y_a`` is ``tool``, larger at ``y_a`` ``pitching``, with
   its ratio margin). Where that rule is ambiguous, or the model has no ``y_t``/``y_a``
   outputs, the check is refused naming ``mode``: give ``omega_rad_s`` instead.

"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.engine.core import modes
from app.engine.core.errors import InvalidParameterError
from app.engine.core.statespace import StateSpace


@dataclass(frozen=True)
class NamedMode:
    """A pole pair found by name or frequency, and how it was decided."""

    pole: complex
    omega_n_rad_s: float
    zeta: float
    rule: str


def oscillatory_poles(sys: StateSpace) -> np.ndarray:
    """Poles with positive imaginary part (one per pair), sorted by natural frequency.

    The same selection as the rig build's mode list (imaginary part above 1e-9 of the
    largest |p|), so ``meta.tool_mode_index`` indexes into it.
    """
    lam = np.linalg.eigvals(sys.A).astype(np.complex128)
    scale = max(float(np.max(np.abs(lam))), 1.0)
    osc = lam[lam.imag > 1e-9 * scale]
    return osc[np.argsort(np.abs(osc), kind="stable")]


def _mode(p: complex, rule: str) -> NamedMode:
    wn = abs(p)
    return NamedMode(complex(p), float(wn), float(-p.real / wn), rule)


def dominant_mode(sys: StateSpace, output: str = "y_t", input: str = "w") -> NamedMode:
    """The complex mode with the largest peak contribution ``|r_k| / |Re p_k|`` to one channel.

    Not a mode name (a controller reshapes residues, so dominance changes identity):
    kept for reports that want the dominant pole of a channel. ``r_k = (C v_k)(w_k^T B)``.

    Raises
    ------
    InvalidParameterError
        When the model has no oscillatory pole (``field="mode"``).
    """
    sub = sys.select([output], [input])
    lam, V = np.linalg.eig(sub.A)
    res = (sub.C @ V)[0] * np.linalg.solve(V, sub.B.astype(np.complex128))[:, 0]
    if not np.any(lam.imag > 0):
        raise InvalidParameterError("the model has no oscillatory mode (no complex pole pair)", field="mode")
    contrib = np.where(lam.imag > 0, np.abs(res) / np.maximum(np.abs(lam.real), 1e-300), -1.0)
    k = int(np.argmax(contrib))
    return _mode(complex(lam[k]), f"the mode dominating {output}/{input} (largest |r_k|/|Re p_k|)")


def find_mode(
    sys: StateSpace,
    mode: str | None = None,
    omega_rad_s: float | None = None,
    tolerance: float = 0.05,
    meta: Mapping[str, Any] | None = None,
    output: str = "y_t",
    input: str = "w",
) -> NamedMode:
    """The pole pair a ``damping`` or ``baseline`` check means.

    Parameters
    ----------
    sys
        The model.
    mode
        ``"tool"`` or ``"pitching"``; or None with ``omega_rad_s``.
    omega_rad_s, tolerance
        The oscillatory pole whose natural frequency is nearest ``omega_rad_s``, which
        must lie within ``tolerance`` (relative) of it.
    meta
        The stored model's metadata (``tool_mode_index``/``pitching_mode_index`` of a
        rig build), or None.
    output, input
        Kept for the callers' signature (the channel of the check); the names do not
        depend on it.

    Raises
    ------
    InvalidParameterError
        No mode by that name, no oscillatory pole near ``omega_rad_s``, or a stored
        index the model does not have (``field="mode"`` or ``"omega_rad_s"``).
    """
    osc = oscillatory_poles(sys)
    if mode is None:
        if omega_rad_s is None:
            raise InvalidParameterError("give a mode name or omega_rad_s", field="mode")
        if osc.size == 0:
            raise InvalidParameterError("the model has no oscillatory mode (no complex pole pair)", field="omega_rad_s")
        k = int(np.argmin(np.abs(np.abs(osc) - omega_rad_s)))
        wn = float(abs(osc[k]))
        if abs(wn - omega_rad_s) > tolerance * omega_rad_s:
            raise InvalidParameterError(
                f"no mode within {tolerance:g} (relative) of {omega_rad_s:g} rad/s; the nearest is at {wn:.6g} rad/s",
                field="omega_rad_s")
        return _mode(complex(osc[k]), f"the mode nearest {omega_rad_s:g} rad/s (within {tolerance:g})")
    key = f"{mode}_mode_index"
    index = (meta or {}).get(key)
    if index is not None and (isinstance(index, bool) or not isinstance(index, int) or not 1 <= index <= osc.size):
        raise InvalidParameterError(
            f"meta.{key} = {index!r} but the model has {osc.size} oscillatory modes", field="mode")
    if mode not in (modes.TOOL, modes.PITCHING):
        raise InvalidParameterError(f"unknown mode {mode!r}; name tool or pitching, or give omega_rad_s", field="mode")
    named = modes.names_for_model(sys.A, sys.B, sys.C, sys.outputs, meta)
    m = named.get(mode)
    if m is not None and m.identity == "named":
        if index is not None:
            return _mode(m.pole, f"meta.{key} = {index} (the rig build's energy-share criterion)")
        return _mode(m.pole, f"the {mode} mode by the {m.rule} rule ({m.reason}; confidence {m.confidence:.3g})")
    amb = [x for x in named.modes if x.identity == "ambiguous" and mode in x.reason]
    why = amb[0].reason if amb else (f"no mode meets the {mode} rule (docs/modes.md)" if modes.TOOL_OUTPUT in sys.outputs
                                     and modes.BASE_OUTPUT in sys.outputs else
                                     f"the model has no {modes.TOOL_OUTPUT}/{modes.BASE_OUTPUT} outputs to name it by")
    raise InvalidParameterError(f"the {mode} mode is not decided: {why}; give omega_rad_s and tolerance instead",
                                field="mode")
