"""The one JSON policy of hilstab's results, for the engine, the service and the CLI.

Every result (an engine ``to_dict()``, an analysis the service stores, a CLI ``--json``
line) becomes plain JSON through :func:`plain`, and one rule holds for numbers that are
not finite:

* A NaN or infinity reaching :func:`plain` is refused: :class:`NonFiniteError`, a 422
  ``NonFiniteValue`` naming the path (``"lobes[0].b_lim[3]"``), and nothing is stored. A
  number that is not finite is not a verified result.
* A field may be ``null`` in place of a non-finite value only where its documentation
  says so, with the reason (for example ``b_max`` is null when the channel has no
  stability limit, with ``b_max_note``; an envelope point is null where no chatter
  frequency meets the phase condition). The code that builds such a field says so
  explicitly with :func:`nullable`; nothing turns a NaN into null silently.

docs/service.md lists the nullable fields.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from app.engine.core.errors import NonFiniteError


def nullable(value: Any) -> float | None:
    """A float, or None where ``value`` is None, NaN or infinite.

    Use only for a field documented as "null when ...": the answer must carry the reason
    (a note field, or the field's stated meaning of null).
    """
    if value is None:
        return None
    f = float(value)
    return f if math.isfinite(f) else None


def nullable_floats(values: Mapping[str, Any]) -> dict[str, Any]:
    """``values`` with :func:`nullable` applied to its float entries (a table of figures
    documented as "null when not finite"); other entries are left to :func:`plain`."""
    return {k: nullable(v) if isinstance(v, (float, np.floating)) else v for k, v in values.items()}


def plain(value: Any, path: str = "") -> Any:
    """JSON-ready plain types: mappings, lists, str, bool, int, finite float, None.

    numpy scalars and arrays become Python numbers and lists, tuples become lists, mapping
    keys strings.

    Raises
    ------
    NonFiniteError
        For NaN or infinity, naming the path (``"spindle_speed_rpm[1]"``).
    TypeError
        For a complex number (split it into real and imag first) or another type.
    """
    if isinstance(value, Mapping):
        return {str(k): plain(v, f"{path}.{k}" if path else str(k)) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [plain(v, f"{path}[{i}]") for i, v in enumerate(value)]
    if isinstance(value, np.ndarray):
        return plain(value.tolist(), path)
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer, int)):
        return int(value)
    if isinstance(value, (np.floating, float)):
        f = float(value)
        if not math.isfinite(f):
            raise NonFiniteError(f"{path or 'value'} is {f}; numbers must be finite", field=path or None)
        return f
    if isinstance(value, (np.complexfloating, complex)):
        raise TypeError(f"{path or 'value'}: complex numbers must be split into real and imag")
    if value is None or isinstance(value, str):
        return value
    raise TypeError(f"{path or 'value'}: a {type(value).__name__} is not JSON")
