"""The generalised plant of a synthesis problem, and its set-up from a named model.

A synthesis problem is posed on the generalised plant (Zhou, Doyle and Glover 1996,
ch. 14; Scherer, Gahinet and Chilali 1997, eq. (1))

    dx/dt = A x + B1 w + B2 u
    z     = C1 x + D11 w + D12 u
    y     = C2 x + D21 w + D22 u

with w the disturbances (for the rig: the emulated cutting force), u the control,
z the weighted performance outputs and y the measurements. It is either given as
printed (a textbook problem) or built from a stored model and the *roles* of its
channels (:func:`from_model`).

Besides the ``z`` rows used by the objective, the plant keeps two *auxiliary*
channels the constraints and the b_max method need, in original units:

* ``cutting``: the unweighted channel g_yt,w (row of C/D of the tool-tip output and
  column of the cutting-force input), eq. (5.15) of the source;
* ``effort``: u itself (C = 0, D12 = I), for the control-effort bound w -> u.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import numpy.typing as npt

from app.engine.core.errors import (
    DimensionMismatchError,
    EngineError,
    InvalidParameterError,
    NonFiniteError,
    UnknownChannelError,
)
from app.engine.core.statespace import StateSpace

FloatArray = npt.NDArray[np.float64]

#: Role names a model-based request may use.
ROLE_NAMES = ("control", "disturbance", "performance", "measured", "cutting_output", "cutting_input")
#: Weight names a model-based request may use.
WEIGHT_NAMES = ("performance", "control")
#: Default control-effort weight, relative to the largest open-loop gain from the control
#: to the performance outputs (see docs/synthesis.md, "Defaults").
DEFAULT_RELATIVE_CONTROL_WEIGHT = 0.1
#: Largest magnitude of a plant entry (and of a weighted model entry). Beyond it the
#: products the scaling, the LMIs and the verification form (B B^T, C W C^T, gamma^2)
#: overflow float64 (max 1.8e308): such a problem is numerically meaningless, and is
#: refused naming the matrix rather than answered with silent infinities.
MAX_ENTRY = 1e150


class NotStabilisableError(EngineError):
    """A plant with an unstable (or marginal) mode the control input cannot move."""

    code = "NotStabilisable"


class NotDetectableError(EngineError):
    """A plant with an unstable (or marginal) mode the measurements cannot see."""

    code = "NotDetectable"


class UnknownRoleError(EngineError):
    """A role or weight name the synthesis set-up does not know."""

    code = "UnknownRole"


@dataclass(frozen=True)
class Channel:
    """An input-output channel of the plant in affine form, for constraints.

    ``out = Cz x + Dzw w_sel + Dzu u`` driven by ``w_sel = columns`` of the
    disturbance vector: ``B = B1[:, cols]``, ``D21 = D21[:, cols]``.
    """

    Bw: FloatArray
    Dw21: FloatArray
    Cz: FloatArray
    Dzw: FloatArray
    Dzu: FloatArray
    name: str


@dataclass(frozen=True)
class GeneralizedPlant:
    """The nine matrices of a generalised plant, validated, plus channel names.

    Attributes
    ----------
    A, B1, B2, C1, C2, D11, D12, D21, D22
        Shapes (n, n), (n, nw), (n, nu), (nz, n), (ny, n), (nz, nw), (nz, nu),
        (ny, nw), (ny, nu).
    w_names, u_names, z_names, y_names
        Channel names.
    cutting
        The (input index, output-row matrices) of the b_max channel, or None.
    state_feedback_map
        When the measurements determine the state (C2 square invertible, D21 = D22 = 0):
        the matrix ``C2^-1`` turning a state-feedback gain into a gain on y.
    units
        Units of the source model.
    """

    A: FloatArray
    B1: FloatArray
    B2: FloatArray
    C1: FloatArray
    C2: FloatArray
    D11: FloatArray
    D12: FloatArray
    D21: FloatArray
    D22: FloatArray
    w_names: tuple[str, ...]
    u_names: tuple[str, ...]
    z_names: tuple[str, ...]
    y_names: tuple[str, ...]
    cutting: Channel | None = None
    units: dict[str, str] | None = None

    @property
    def n(self) -> int:
        return int(self.A.shape[0])

    @property
    def nw(self) -> int:
        return int(self.B1.shape[1])

    @property
    def nu(self) -> int:
        return int(self.B2.shape[1])

    @property
    def nz(self) -> int:
        return int(self.C1.shape[0])

    @property
    def ny(self) -> int:
        return int(self.C2.shape[0])

    def state_measured(self) -> bool:
        """True when y determines x exactly: C2 square, well-conditioned, D21 = D22 = 0."""
        if self.ny != self.n or np.any(self.D21 != 0) or np.any(self.D22 != 0):
            return False
        return bool(np.linalg.cond(self.C2) < 1e10)

    def main_channel(self) -> Channel:
        """w -> z, the objective channel."""
        return Channel(self.B1, self.D21, self.C1, self.D11, self.D12, "z")

    def effort_channel(self) -> Channel:
        """w -> u, for the control-effort bound (``max_control_hinf``)."""
        return Channel(
            self.B1, self.D21, np.zeros((self.nu, self.n)), np.zeros((self.nu, self.nw)),
            np.eye(self.nu), "u",
        )

    def to_dict(self) -> dict[str, Any]:
        """The nine matrices and the names as JSON-ready lists."""
        out: dict[str, Any] = {k: getattr(self, k).tolist() for k in MATRIX_NAMES}
        out.update(w=list(self.w_names), u=list(self.u_names), z=list(self.z_names), y=list(self.y_names))
        return out


MATRIX_NAMES = ("A", "B1", "B2", "C1", "C2", "D11", "D12", "D21", "D22")


def _matrix(name: str, value: Any) -> FloatArray:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise DimensionMismatchError(f"{name} must be a matrix of numbers ({exc})", field=f"plant.{name}") from exc
    if arr.ndim == 0:
        arr = arr.reshape(1, 1)
    if arr.ndim != 2:
        raise DimensionMismatchError(f"{name} must be a list of rows (2-D), got {arr.ndim}-D", field=f"plant.{name}")
    if not np.all(np.isfinite(arr)):
        raise NonFiniteError(f"{name} has NaN or infinite entries", field=f"plant.{name}")
    _check_magnitude(arr, name, f"plant.{name}")
    return arr


def _check_magnitude(arr: FloatArray, name: str, field: str) -> None:
    """Refuse entries above :data:`MAX_ENTRY` in magnitude, naming the first one."""
    if arr.size == 0:
        return
    mag = np.abs(arr)
    k = int(np.argmax(mag))
    if float(mag.flat[k]) > MAX_ENTRY:
        i, j = np.unravel_index(k, arr.shape)
        raise InvalidParameterError(
            f"{name}[{i}][{j}] = {float(arr[i, j]):.3g}: entries above {MAX_ENTRY:.0e} in magnitude make the "
            "synthesis problem numerically meaningless (its products overflow); rescale the units",
            field=field,
        )


def plant_from_arrays(
    A: Any, B1: Any, B2: Any, C1: Any, C2: Any,
    D11: Any | None = None, D12: Any | None = None, D21: Any | None = None, D22: Any | None = None,
    w_names: Sequence[str] | None = None, u_names: Sequence[str] | None = None,
    z_names: Sequence[str] | None = None, y_names: Sequence[str] | None = None,
    cutting: tuple[int, int] | None = None,
) -> GeneralizedPlant:
    """Validate and build a generalised plant from its nine matrices.

    Parameters
    ----------
    A, B1, B2, C1, C2, D11, D12, D21, D22
        The matrices; missing D blocks are zero.
    w_names, u_names, z_names, y_names
        Optional channel names (``w1``, ``u1``, ... by default).
    cutting
        Optional ``(w index, z index)`` of the channel the ``bmax`` method acts on
        (taken from the *unweighted* rows of C1/D11/D12).

    Raises
    ------
    DimensionMismatchError
        Blocks that do not fit together; ``field`` is ``"plant.<matrix>"``.
    NonFiniteError
        NaN or infinite entries.
    """
    a = _matrix("A", A)
    if a.shape[0] != a.shape[1] or a.shape[0] == 0:
        raise DimensionMismatchError(f"A must be square and non-empty, got {a.shape[0]}x{a.shape[1]}", field="plant.A")
    n = a.shape[0]
    b1, b2, c1, c2 = _matrix("B1", B1), _matrix("B2", B2), _matrix("C1", C1), _matrix("C2", C2)
    for name, m, axis in (("B1", b1, 0), ("B2", b2, 0), ("C1", c1, 1), ("C2", c2, 1)):
        if m.shape[axis] != n:
            what = "rows" if axis == 0 else "columns"
            raise DimensionMismatchError(f"{name} has {m.shape[axis]} {what} but A is {n}x{n}", field=f"plant.{name}")
    nw, nu, nz, ny = b1.shape[1], b2.shape[1], c1.shape[0], c2.shape[0]
    for name, cnt in (("B1", nw), ("B2", nu), ("C1", nz), ("C2", ny)):
        if cnt == 0:
            raise DimensionMismatchError(f"{name} must not be empty", field=f"plant.{name}")

    def dblock(name: str, value: Any | None, shape: tuple[int, int]) -> FloatArray:
        if value is None:
            return np.zeros(shape)
        d = _matrix(name, value)
        if d.shape != shape:
            raise DimensionMismatchError(
                f"{name} is {d.shape[0]}x{d.shape[1]} but the other blocks make it {shape[0]}x{shape[1]}",
                field=f"plant.{name}",
            )
        return d

    d11 = dblock("D11", D11, (nz, nw))
    d12 = dblock("D12", D12, (nz, nu))
    d21 = dblock("D21", D21, (ny, nw))
    d22 = dblock("D22", D22, (ny, nu))

    def names(kind: str, given: Sequence[str] | None, count: int, prefix: str) -> tuple[str, ...]:
        if given is None:
            return tuple(f"{prefix}{i + 1}" for i in range(count))
        out = tuple(str(g) for g in given)
        if len(out) != count:
            raise DimensionMismatchError(f"{len(out)} {kind} names for {count} channels", field=f"plant.{kind}")
        return out

    cut: Channel | None = None
    if cutting is not None:
        wi, zi = cutting
        if not (0 <= wi < nw and 0 <= zi < nz):
            raise InvalidParameterError(f"cutting channel (w {wi}, z {zi}) is out of range", field="roles.cutting_output")
        cut = Channel(b1[:, [wi]], d21[:, [wi]], c1[[zi], :], d11[[zi]][:, [wi]], d12[[zi], :], "cutting")
    return GeneralizedPlant(
        a, b1, b2, c1, c2, d11, d12, d21, d22,
        names("w", w_names, nw, "w"), names("u", u_names, nu, "u"),
        names("z", z_names, nz, "z"), names("y", y_names, ny, "y"), cut,
    )


def plant_from_dict(data: Mapping[str, Any]) -> GeneralizedPlant:
    """A plant from the JSON body ``{"A", "B1", "B2", "C1", "C2", "D11", ...}``.

    Optional keys: ``w``, ``u``, ``z``, ``y`` (names) and ``cutting``
    (``{"w": index, "z": index}``).

    Raises
    ------
    DimensionMismatchError
        A required matrix missing (``field="plant.<name>"``) or blocks that do not fit.
    UnknownRoleError
        A key that is not one of the above.
    """
    if not isinstance(data, Mapping):
        raise DimensionMismatchError("plant must be an object of matrices", field="plant")
    allowed = set(MATRIX_NAMES) | {"w", "u", "z", "y", "cutting"}
    for key in data:
        if key not in allowed:
            raise UnknownRoleError(f"unknown plant key {key!r}; expected {sorted(allowed)}", field=f"plant.{key}")
    for key in ("A", "B1", "B2", "C1", "C2"):
        if key not in data:
            raise DimensionMismatchError(f"the plant needs {key}", field=f"plant.{key}")
    cutting = data.get("cutting")
    cut: tuple[int, int] | None = None
    if cutting is not None:
        try:
            cut = (int(cutting.get("w", 0)), int(cutting.get("z", 0)))
        except (AttributeError, TypeError, ValueError) as exc:
            raise InvalidParameterError("cutting must be {\"w\": index, \"z\": index}", field="plant.cutting") from exc
    return plant_from_arrays(
        data["A"], data["B1"], data["B2"], data["C1"], data["C2"],
        data.get("D11"), data.get("D12"), data.get("D21"), data.get("D22"),
        data.get("w"), data.get("u"), data.get("z"), data.get("y"), cut,
    )


def _as_list(value: Any, field: str) -> list[str]:
    if isinstance(value, str):
        return [value]
    if isinstance(value, Sequence) and all(isinstance(v, str) for v in value) and len(value) > 0:
        return list(value)
    raise InvalidParameterError(f"{field} must be a channel name or a non-empty list of names", field=field)


def _hinf_estimate(A: FloatArray, B: FloatArray, C: FloatArray) -> float:
    """Largest gain of C (sI - A)^-1 B over a grid around A's poles (a scale, not a norm)."""
    lam = np.linalg.eigvals(A)
    w = np.unique(np.concatenate([np.abs(lam), np.abs(lam.imag), [0.0]]))
    best = 0.0
    n = A.shape[0]
    for om in w:
        M = 1j * om * np.eye(n) - A
        if np.linalg.cond(M) > 1e12:
            continue
        best = max(best, float(np.linalg.norm(C @ np.linalg.solve(M, B), 2)))
    if best == 0.0:
        scale = max(float(np.max(np.abs(lam))), 1.0)
        best = float(np.linalg.norm(C, 2) * np.linalg.norm(B, 2) / scale)
    return best


def from_model(
    sys: StateSpace,
    roles: Mapping[str, Any] | None = None,
    weights: Mapping[str, Any] | None = None,
) -> GeneralizedPlant:
    """Build the generalised plant of a stored model from the roles of its channels.

    Parameters
    ----------
    sys
        The model, e.g. eq. (5.14)/(5.20) with inputs ``u``, ``w`` and the measured
        states as outputs.
    roles
        ``{"control": "u", "disturbance": ["w"], "performance": ["y_t"],
        "measured": [...], "cutting_output": "y_t", "cutting_input": "w"}``; every key
        optional. ``measured`` defaults to all outputs; ``cutting_*`` default to the
        first performance output and the first disturbance.
    weights
        ``{"performance": {"y_t": 1.0} | number, "control": rho}``. The performance
        output is ``z = [W_p y_p; rho u]``. ``rho`` defaults to
        ``DEFAULT_RELATIVE_CONTROL_WEIGHT`` times the largest open-loop gain from the
        control to the weighted performance outputs, so the default trade-off is
        independent of the model's units.

    Returns
    -------
    GeneralizedPlant
        With the cutting channel set (unweighted) for the ``bmax`` method.

    Raises
    ------
    UnknownRoleError
        An unknown role or weight key (``field="roles.<key>"``).
    UnknownChannelError
        A channel name the model does not have (``field="roles.<role>"``).
    InvalidParameterError
        Overlapping roles, negative or non-finite weights.
    """
    roles = dict(roles or {})
    weights = dict(weights or {})
    r, wp = _resolve_roles(sys, roles, weights)
    u_names, w_names, p_names, m_names = r.u_names, r.w_names, r.p_names, r.m_names
    iu, iw, ip, im, ic_out = r.iu, r.iw, r.ip, r.im, r.ic_out
    cut_in = r.cut_in

    A = np.array(sys.A)
    B, C, D = np.array(sys.B), np.array(sys.C), np.array(sys.D)
    for mname, M in (("A", A), ("B", B), ("C", C), ("D", D)):
        _check_magnitude(M, f"the model's {mname}", "model")
    B1, B2 = B[:, iw], B[:, iu]
    Cp, Dpw, Dpu = C[ip, :] * wp[:, None], D[np.ix_(ip, iw)] * wp[:, None], D[np.ix_(ip, iu)] * wp[:, None]
    for mname, M in (("C1", Cp), ("D11", Dpw), ("D12", Dpu)):
        _check_magnitude(M, f"the weighted performance block {mname}", "weights.performance")
    rho_in = weights.get("control")
    if rho_in is None:
        rho = DEFAULT_RELATIVE_CONTROL_WEIGHT * _hinf_estimate(A, B2, Cp)
        if not rho > 0:
            rho = DEFAULT_RELATIVE_CONTROL_WEIGHT
    else:
        rho = _positive(rho_in, "weights.control")
    _check_magnitude(np.array([[rho]]), "the control weight", "weights.control")
    nu = len(iu)
    C1 = np.vstack([Cp, np.zeros((nu, A.shape[0]))])
    D11 = np.vstack([Dpw, np.zeros((nu, len(iw)))])
    D12 = np.vstack([Dpu, rho * np.eye(nu)])
    C2, D21, D22 = C[im, :], D[np.ix_(im, iw)], D[np.ix_(im, iu)]
    cw = w_names.index(cut_in)
    cutting = Channel(
        B1[:, [cw]], D21[:, [cw]], C[[ic_out], :], D[[ic_out]][:, [iw[cw]]], D[[ic_out]][:, iu], "cutting"
    )
    z_names = [f"{w:g}*{p}" if w != 1.0 else p for w, p in zip(wp, p_names, strict=True)] + [f"{rho:.4g}*{u}" for u in u_names]
    plant = plant_from_arrays(A, B1, B2, C1, C2, D11, D12, D21, D22, w_names, u_names, z_names, m_names)
    return GeneralizedPlant(
        plant.A, plant.B1, plant.B2, plant.C1, plant.C2, plant.D11, plant.D12, plant.D21, plant.D22,
        plant.w_names, plant.u_names, plant.z_names, plant.y_names, cutting, dict(sys.units),
    )


class _HasChannels(Protocol):
    """Anything with channel names (a StateSpace, or a stored model's names alone)."""

    @property
    def inputs(self) -> Sequence[str]: ...

    @property
    def outputs(self) -> Sequence[str]: ...


@dataclass(frozen=True)
class _Channels:
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]


def _resolve_roles(sys: _HasChannels, roles: Mapping[str, Any],
                   weights: Mapping[str, Any]) -> tuple[_Roles, FloatArray]:
    """The channels by role and the performance weights, validated (unknown keys, names, weights)."""
    for key in roles:
        if key not in ROLE_NAMES:
            raise UnknownRoleError(f"unknown role {key!r}; the roles are {list(ROLE_NAMES)}", field=f"roles.{key}")
    for key in weights:
        if key not in WEIGHT_NAMES:
            raise UnknownRoleError(f"unknown weight {key!r}; the weights are {list(WEIGHT_NAMES)}", field=f"weights.{key}")
    r = _Roles.of(sys, roles, weights.get("performance"))
    return r, _performance_weights(weights.get("performance"), r.p_names)


def check_roles(inputs: Sequence[str], outputs: Sequence[str], roles: Mapping[str, Any] | None = None,
                weights: Mapping[str, Any] | None = None) -> None:
    """Check channel roles and weight keys against the channel names alone.

    The same checks (and errors, with the same ``field``) as :func:`from_model`, without the
    model's arrays: a service can refuse an unknown channel before it reads a large model or
    estimates the cost of its synthesis.

    Raises
    ------
    UnknownRoleError, UnknownChannelError, InvalidParameterError
        As :func:`from_model`.
    """
    _resolve_roles(_Channels(tuple(inputs), tuple(outputs)), dict(roles or {}), dict(weights or {}))


@dataclass(frozen=True)
class _Roles:
    """The channels of a model by role: names and indices (control u, disturbance w,
    performance, measured, and the cutting channel's output and input)."""

    u_names: list[str]
    w_names: list[str]
    p_names: list[str]
    m_names: list[str]
    iu: list[int]
    iw: list[int]
    ip: list[int]
    im: list[int]
    ic_out: int
    cut_in: str

    @classmethod
    def of(cls, sys: _HasChannels, roles: Mapping[str, Any], pw: Any) -> _Roles:
        """Resolve ``roles`` on ``sys`` (defaults: u, w, the weighted or y_t performance, every output)."""

        def index(names: list[str], role: str, available: Sequence[str], side: str) -> list[int]:
            out = []
            for nm in names:
                if nm not in available:
                    raise UnknownChannelError(f"{role} {side} {nm!r} is not in the model; it has {list(available)}",
                                              field=f"roles.{role}")
                out.append(list(available).index(nm))
            return out

        u_names = _as_list(roles.get("control", "u"), "roles.control")
        w_names = _as_list(roles.get("disturbance", "w"), "roles.disturbance")
        default_perf = list(pw.keys()) if isinstance(pw, Mapping) and pw else ["y_t"]
        p_names = _as_list(roles.get("performance", default_perf), "roles.performance")
        m_names = _as_list(roles.get("measured", list(sys.outputs)), "roles.measured")
        iu, iw = index(u_names, "control", sys.inputs, "input"), index(w_names, "disturbance", sys.inputs, "input")
        if set(iu) & set(iw):
            raise InvalidParameterError("an input cannot be both control and disturbance", field="roles.disturbance")
        ip = index(p_names, "performance", sys.outputs, "output")
        im = index(m_names, "measured", sys.outputs, "output")
        cut_out = roles.get("cutting_output", p_names[0])
        cut_in = roles.get("cutting_input", w_names[0])
        if not isinstance(cut_out, str):
            raise InvalidParameterError("cutting_output must be one output name", field="roles.cutting_output")
        if not isinstance(cut_in, str):
            raise InvalidParameterError("cutting_input must be one input name", field="roles.cutting_input")
        ic_out = index([cut_out], "cutting_output", sys.outputs, "output")[0]
        if cut_in not in w_names:
            raise UnknownChannelError(
                f"cutting_input {cut_in!r} must be one of the disturbance inputs {w_names}", field="roles.cutting_input"
            )
        return cls(u_names, w_names, p_names, m_names, iu, iw, ip, im, ic_out, cut_in)


def _performance_weights(pw: Any, p_names: list[str]) -> FloatArray:
    """W_p per performance output: 1, one number for all, or ``{name: weight}``."""
    wp = np.ones(len(p_names))
    if isinstance(pw, Mapping):
        for k, v in pw.items():
            if k not in p_names:
                raise UnknownChannelError(f"weight for {k!r}, which is not a performance output {p_names}",
                                          field="weights.performance")
            wp[p_names.index(k)] = _positive(v, "weights.performance")
    elif pw is not None:
        wp[:] = _positive(pw, "weights.performance")
    return wp


def _positive(v: Any, field: str) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError) as exc:
        raise InvalidParameterError(f"{field} must be a number", field=field) from exc
    if not np.isfinite(x) or x <= 0:
        raise InvalidParameterError(f"{field} must be a finite number > 0, got {v!r}", field=field)
    return x


def _fmt(p: complex) -> str:
    if abs(p.imag) < 1e-12 * max(1.0, abs(p)):
        return f"{p.real:.6g}"
    return f"{p.real:.6g}±{abs(p.imag):.6g}j"


def check_stabilisable(plant: GeneralizedPlant, tol: float = 1e-9) -> None:
    """PBH test: rank [A - lambda I, B2] = n for every eigenvalue with Re lambda >= 0.

    Raises
    ------
    NotStabilisableError
        Naming the uncontrollable unstable mode (``field="B2"`` or the control role).
    """
    _pbh(plant.A, plant.B2, tol, "stabilisable", "control input", "plant.B2", NotStabilisableError)


def check_detectable(plant: GeneralizedPlant, tol: float = 1e-9) -> None:
    """PBH test: rank [A - lambda I; C2] = n for every eigenvalue with Re lambda >= 0."""
    _pbh(plant.A.T, plant.C2.T, tol, "detectable", "measurements", "plant.C2", NotDetectableError)


def _pbh(A: FloatArray, B: FloatArray, tol: float, what: str, by: str, field: str, err: type[EngineError]) -> None:
    n = A.shape[0]
    lam = np.linalg.eigvals(A)
    scale = max(float(np.linalg.norm(A, 2)), float(np.linalg.norm(B, 2)), 1e-300)
    for p in lam:
        if p.real < -tol * max(1.0, abs(p)):
            continue
        M = np.hstack([A - p * np.eye(n), B.astype(np.complex128)])
        s = np.linalg.svd(M, compute_uv=False)
        if s[n - 1] <= 1e-9 * scale:
            raise err(
                f"the plant is not {what}: the mode at {_fmt(complex(p))} (Re >= 0) is not reached by the {by}",
                field=field,
            )
