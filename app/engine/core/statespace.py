"""Named, validated continuous-time state-space models.

``StateSpace`` is the one model type the engine passes around: the four matrices
plus the names of the inputs and outputs (``u``, ``w``, ``y_a``, ``y_t``...) and the
units of length, force and time the numbers are in.

Examples
--------
>>> import numpy as np
>>> from app.engine.core.statespace import StateSpace
>>> sys = StateSpace.from_arrays(
...     A=[[0.0, 1.0], [-4.0, -0.4]], B=[[0.0], [1.0]], C=[[1.0, 0.0]],
...     inputs=["w"], outputs=["y_t"])
>>> sys.n_states, sys.inputs, sys.D.shape
(2, ('w',), (1, 1))
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import numpy.typing as npt

from app.engine.core.errors import (
    DimensionMismatchError,
    InvalidParameterError,
    NonFiniteError,
    UnknownChannelError,
)

FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]

#: Units a model may declare, and their factor to SI.
LENGTH_UNITS: dict[str, float] = {"m": 1.0, "mm": 1e-3, "um": 1e-6}
FORCE_UNITS: dict[str, float] = {"N": 1.0, "kN": 1e3}
TIME_UNITS: dict[str, float] = {"s": 1.0}
DEFAULT_UNITS: dict[str, str] = {"length": "m", "force": "N", "time": "s"}


def validate_units(units: Mapping[str, str] | None) -> dict[str, str]:
    """Check a units mapping and fill in defaults.

    Parameters
    ----------
    units
        ``{"length": "mm"|"m"|"um", "force": "N"|"kN", "time": "s"}``; missing keys
        take the SI default.

    Raises
    ------
    InvalidParameterError
        For an unknown key or unit, with ``field`` naming it (``"units.length"``).
    """
    out = dict(DEFAULT_UNITS)
    allowed = {"length": LENGTH_UNITS, "force": FORCE_UNITS, "time": TIME_UNITS}
    for key, value in (units or {}).items():
        if key not in allowed:
            raise InvalidParameterError(
                f"unknown unit kind {key!r}; expected one of {sorted(allowed)}", field=f"units.{key}"
            )
        if value not in allowed[key]:
            raise InvalidParameterError(
                f"unknown {key} unit {value!r}; expected one of {sorted(allowed[key])}",
                field=f"units.{key}",
            )
        out[key] = value
    return out


def response_unit_factor(model_units: Mapping[str, str], data_units: Mapping[str, str]) -> float:
    """Factor turning a response (length per force) in the model's units into the data's.

    A response ``y / f`` in ``L_m / F_m`` equals ``(L_m / L_d) (F_d / F_m)`` in ``L_d / F_d``
    (velocities carry the same length unit; time is seconds throughout).
    """
    lm = LENGTH_UNITS[model_units.get("length", "m")]
    ld = LENGTH_UNITS[data_units.get("length", "m")]
    fm = FORCE_UNITS[model_units.get("force", "N")]
    fd = FORCE_UNITS[data_units.get("force", "N")]
    return (lm / ld) * (fd / fm)


def _as_matrix(name: str, value: Any, shape: tuple[int | None, int | None] | None = None) -> FloatArray:
    if isinstance(value, (list, tuple)) and value and all(isinstance(r, (list, tuple)) for r in value):
        lengths = {len(r) for r in value}
        if len(lengths) > 1:
            raise DimensionMismatchError(
                f"the rows of {name} have different lengths {sorted(lengths)}; a matrix needs equal rows", field=name
            )
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise DimensionMismatchError(f"{name} must be a matrix of numbers ({exc})", field=name) from exc
    if arr.ndim == 1 and arr.size == 0:
        rows = shape[0] if shape and shape[0] is not None else 0
        cols = shape[1] if shape and shape[1] is not None else 0
        if rows * cols != 0:
            raise DimensionMismatchError(f"{name} is empty but must be {rows}x{cols}", field=name)
        arr = arr.reshape(rows, cols)
    if arr.ndim != 2:
        raise DimensionMismatchError(
            f"{name} must be a list of rows (2-D), got {arr.ndim}-D", field=name
        )
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise NonFiniteError(
            f"{name}[{bad[0]}][{bad[1]}] is {arr[tuple(bad)]}; entries must be finite", field=name
        )
    return arr


def _check_names(kind: str, names: Sequence[str], count: int) -> tuple[str, ...]:
    names = tuple(str(n) for n in names)
    if len(names) != count:
        raise DimensionMismatchError(
            f"{len(names)} {kind} names given but the matrices have {count} {kind}", field=kind
        )
    seen: set[str] = set()
    for n in names:
        if not n.strip():
            raise InvalidParameterError(f"{kind} names must not be empty", field=kind)
        if n in seen:
            raise InvalidParameterError(f"duplicate {kind[:-1]} name {n!r}", field=kind)
        seen.add(n)
    return names


@dataclass(frozen=True)
class StateSpace:
    """A continuous-time LTI model ``dx/dt = A x + B u``, ``y = C x + D u``.

    Build it with :meth:`from_arrays`, which validates shapes, finiteness and names.

    Attributes
    ----------
    A, B, C, D
        float64 arrays of shapes (n, n), (n, m), (p, n), (p, m).
    inputs, outputs
        Channel names, one per column of B and row of C.
    units
        ``{"length", "force", "time"}`` units of the numbers.
    states
        Optional state names (``("y_a", "y_t", "dy_a", "dy_t")`` in measured-output form).
    """

    A: FloatArray
    B: FloatArray
    C: FloatArray
    D: FloatArray
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    units: dict[str, str] = field(default_factory=lambda: dict(DEFAULT_UNITS))
    states: tuple[str, ...] | None = None

    @classmethod
    def from_arrays(
        cls,
        A: Any,
        B: Any,
        C: Any,
        D: Any | None = None,
        inputs: Sequence[str] | None = None,
        outputs: Sequence[str] | None = None,
        units: Mapping[str, str] | None = None,
        states: Sequence[str] | None = None,
    ) -> StateSpace:
        """Validate and build a model.

        Raises
        ------
        DimensionMismatchError
            Non-square A, or B, C, D, names that do not fit A (``field`` names the matrix).
        NonFiniteError
            NaN or infinite entries.
        InvalidParameterError
            Unknown units, empty or duplicate channel names.
        """
        a = _as_matrix("A", A)
        if a.shape[0] != a.shape[1]:
            raise DimensionMismatchError(f"A must be square, got {a.shape[0]}x{a.shape[1]}", field="A")
        n = a.shape[0]
        if n == 0:
            raise DimensionMismatchError("A must have at least one state", field="A")
        b = _as_matrix("B", B, (n, None))
        if b.shape[0] != n:
            raise DimensionMismatchError(f"B has {b.shape[0]} rows but A is {n}x{n}", field="B")
        c = _as_matrix("C", C, (None, n))
        if c.shape[1] != n:
            raise DimensionMismatchError(f"C has {c.shape[1]} columns but A is {n}x{n}", field="C")
        m, p = b.shape[1], c.shape[0]
        if m == 0:
            raise DimensionMismatchError("B must have at least one column (input)", field="B")
        if p == 0:
            raise DimensionMismatchError("C must have at least one row (output)", field="C")
        if D is None:
            d = np.zeros((p, m))
        else:
            d = _as_matrix("D", D, (p, m))
            if d.shape != (p, m):
                raise DimensionMismatchError(
                    f"D is {d.shape[0]}x{d.shape[1]} but C and B make it {p}x{m}", field="D"
                )
        ins = _check_names("inputs", inputs if inputs is not None else [f"u{i + 1}" for i in range(m)], m)
        outs = _check_names("outputs", outputs if outputs is not None else [f"y{i + 1}" for i in range(p)], p)
        st = _check_names("states", states, n) if states is not None else None
        for arr in (a, b, c, d):
            arr.setflags(write=False)
        return cls(a, b, c, d, ins, outs, validate_units(units), st)

    @property
    def n_states(self) -> int:
        return int(self.A.shape[0])

    def input_index(self, name: str) -> int:
        """Column of B for input ``name``; raises UnknownChannelError naming the choices."""
        try:
            return self.inputs.index(name)
        except ValueError:
            raise UnknownChannelError(
                f"input {name!r} is not in the model; it has {list(self.inputs)}", field="input"
            ) from None

    def output_index(self, name: str) -> int:
        """Row of C for output ``name``; raises UnknownChannelError naming the choices."""
        try:
            return self.outputs.index(name)
        except ValueError:
            raise UnknownChannelError(
                f"output {name!r} is not in the model; it has {list(self.outputs)}", field="output"
            ) from None

    def select(self, outputs: Sequence[str] | None = None, inputs: Sequence[str] | None = None) -> StateSpace:
        """The sub-model from the named inputs to the named outputs (all when None)."""
        oi = [self.output_index(o) for o in outputs] if outputs is not None else list(range(len(self.outputs)))
        ii = [self.input_index(i) for i in inputs] if inputs is not None else list(range(len(self.inputs)))
        return StateSpace.from_arrays(
            self.A, self.B[:, ii], self.C[oi, :], self.D[np.ix_(oi, ii)],
            [self.inputs[i] for i in ii], [self.outputs[o] for o in oi], self.units, self.states,
        )

    def transform(self, T: Any, states: Sequence[str] | None = None) -> StateSpace:
        """Similarity transform ``x_new = T x``: (T A T^-1, T B, C T^-1, D) (section 5.4.1)."""
        t = np.asarray(T, dtype=np.float64)
        tinv = np.linalg.inv(t)
        return StateSpace.from_arrays(
            t @ self.A @ tinv, t @ self.B, self.C @ tinv, self.D, self.inputs, self.outputs, self.units, states
        )

    def poles(self) -> ComplexArray:
        """Eigenvalues of A, sorted by natural frequency then by imaginary part."""
        return sort_poles(np.linalg.eigvals(self.A))

    def is_stable(self) -> bool:
        return bool(np.all(np.linalg.eigvals(self.A).real < 0.0))

    def to_dict(self) -> dict[str, Any]:
        """The model as the JSON body of ``POST /api/v1/models`` (without the name)."""
        out: dict[str, Any] = {
            "A": self.A.tolist(), "B": self.B.tolist(), "C": self.C.tolist(), "D": self.D.tolist(),
            "inputs": list(self.inputs), "outputs": list(self.outputs), "units": dict(self.units),
        }
        if self.states is not None:
            out["states"] = list(self.states)
        return out

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> StateSpace:
        """Inverse of :meth:`to_dict`; also accepts the model POST body."""
        for key in ("A", "B", "C"):
            if key not in data:
                raise DimensionMismatchError(f"the model needs {key}", field=key)
        return cls.from_arrays(
            data["A"], data["B"], data["C"], data.get("D"), data.get("inputs"), data.get("outputs"),
            data.get("units"), data.get("states"),
        )

    def to_control(self) -> Any:
        """A python-control ``StateSpace`` with the same matrices and names."""
        import control

        return control.ss(self.A, self.B, self.C, self.D, inputs=list(self.inputs), outputs=list(self.outputs))


def sort_poles(poles: npt.ArrayLike) -> ComplexArray:
    """Sort poles by natural frequency |p|, then by imaginary part (negative first)."""
    p = np.asarray(poles, dtype=np.complex128)
    order = np.lexsort((p.imag, np.round(np.abs(p), 12)))
    return p[order]


def natural_frequency_damping(poles: npt.ArrayLike) -> tuple[FloatArray, FloatArray]:
    """Natural frequencies |p| (rad/s) and damping ratios -Re p / |p| of poles.

    A pole at the origin has omega_n = 0 and zeta = 1 by convention (as MATLAB's damp).
    """
    p = np.asarray(poles, dtype=np.complex128)
    wn = np.abs(p)
    with np.errstate(divide="ignore", invalid="ignore"):
        zeta = np.where(wn > 0, -p.real / np.where(wn > 0, wn, 1.0), 1.0)
    return wn.astype(np.float64), zeta.astype(np.float64)


def pole_table(poles: npt.ArrayLike) -> list[dict[str, float]]:
    """Poles as ``[{"real", "imag", "omega_n_rad_s", "zeta"}]`` sorted by natural frequency.

    The damping ratio zeta = -Re p / |p| and omega_n = |p| (second-order form
    s^2 + 2 zeta omega_n s + omega_n^2 of a complex pair).
    """
    p = sort_poles(poles)
    wn, zeta = natural_frequency_damping(p)
    return [
        {"real": float(q.real), "imag": float(q.imag), "omega_n_rad_s": float(w), "zeta": float(z)}
        for q, w, z in zip(p, wn, zeta, strict=True)
    ]


def pole_report(sys: StateSpace) -> dict[str, Any]:
    """``{"n_states", "stable", "poles"}`` of a model (the API's poles answer and ``hilstab poles``):
    stable when every pole has a negative real part; the poles as :func:`pole_table`."""
    p = sys.poles()
    return {"n_states": sys.n_states, "stable": bool(np.all(p.real < 0)), "poles": pole_table(p)}
