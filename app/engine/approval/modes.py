"""Which pole pair of a model is "the tool mode": the one place the approval checks decide it.

The engine names modes in two ways today, and :func:`find_mode` uses them in this order:

1. **A model built from a rig** (``POST /api/v1/rigs/{id}/build``) carries
   ``meta.tool_mode_index`` and ``meta.pitching_mode_index``: the 1-based index, among
   the oscillatory poles (imaginary part > 1e-9 max |p|) sorted by natural frequency,
   of the mode whose strain energy lies mostly in the rig's tool (or base) parts
   (:func:`app.engine.structure.rig.build_rig`, the mode criterion's energy share).
2. **Any other model**: the tool mode is the complex mode that dominates the cutting
   channel (``y_t``/``w`` unless the check says otherwise), the largest peak modal
   contribution ``|r_k| / |Re p_k|``, exactly as synthesis names the closed loop's tool
   mode (:func:`app.engine.synthesis.design.cutting_metrics`). A pitching mode has no
   such rule and must be named by ``omega_rad_s``.

Mode identity is to be unified across the engine later; swap this function then.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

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

    ``r_k = (C v_k)(w_k^T B)`` is the residue of the pole ``p_k`` in the partial-fraction
    sum of the channel; at ``omega = Im p_k`` its term has magnitude about
    ``|r_k| / |Re p_k|``. The rule of :func:`app.engine.synthesis.design.cutting_metrics`.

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
    return _mode(complex(lam[k]), f"the mode dominating {output}/{input} (largest |r_k|/|Re p_k|, as synthesis names it)")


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
        The cutting channel of the dominance rule.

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
    if index is not None:
        if isinstance(index, bool) or not isinstance(index, int) or not 1 <= index <= osc.size:
            raise InvalidParameterError(
                f"meta.{key} = {index!r} but the model has {osc.size} oscillatory modes", field="mode")
        return _mode(complex(osc[index - 1]), f"meta.{key} = {index} (the rig build's energy-share criterion)")
    if mode == "tool":
        return dominant_mode(sys, output, input)
    raise InvalidParameterError(
        f"the {mode} mode is named only for a model built from a rig (meta.{key}); "
        "give omega_rad_s and tolerance instead", field="mode")
