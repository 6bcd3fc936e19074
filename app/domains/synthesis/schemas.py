"""Bodies of the synthesis endpoints."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

from app.domains.responses import NamedModeRead, ResponseModel
from app.domains.size_limits import check_state_dimensions

Method = Literal["hinf", "h2", "lqr", "mixed", "bmax"]
Solver = Literal["clarabel", "scs"]


class Constraints(BaseModel):
    model_config = ConfigDict(extra="forbid")

    min_damping: float | None = Field(default=None, description="Minimum closed-loop damping ratio (a cone), 0-1.")
    min_decay_rate: float | None = Field(default=None, description="Minimum decay rate, Re p <= -alpha (1/s).")
    max_natural_frequency_rad_s: float | None = Field(default=None, description="Largest pole magnitude (a disk), rad/s.")
    max_control_gain: float | None = Field(default=None, description="Spectral-norm bound on the state-feedback gain.")
    max_control_hinf: float | None = Field(
        default=None, description="H-infinity bound on w -> u (control force per disturbance force). bmax defaults to 1.")
    max_hinf: float | None = Field(default=None, description="H-infinity bound on T_zw (the mixed method).")


class SynthesizeOptions(BaseModel):
    model_config = ConfigDict(extra="forbid")

    method: Method = Field(description="hinf, h2, lqr, mixed (H2 under an H-infinity bound) or bmax.")
    constraints: Constraints = Field(default_factory=Constraints)
    solver: Solver = Field(default="clarabel", description="cvxpy solver.")
    backoff: float = Field(default=0.005, gt=0, lt=0.2, description="Relative back-off of the optimum for the certificate.")
    name: str | None = Field(default=None, max_length=200, description="Name of the stored controller.")


class ModelSynthesizeRequest(SynthesizeOptions):
    roles: dict[str, Any] = Field(
        default_factory=dict,
        description='Channel roles: {"control": "u", "disturbance": ["w"], "performance": ["y_t"], '
        '"measured": [...], "cutting_output": "y_t", "cutting_input": "w"}.')
    weights: dict[str, Any] = Field(
        default_factory=dict, description='{"performance": {"y_t": 1.0}, "control": rho} (rho defaults relative to the model).')


_MATRIX = {"type": "array", "minItems": 1, "items": {"type": "array", "items": {"type": "number"}}}
_NAMES = {"type": "array", "items": {"type": "string", "minLength": 1, "maxLength": 200}}

#: What ``plant_from_dict`` accepts, for the OpenAPI document (the block sizes must also agree).
PLANT_SCHEMA: dict[str, Any] = {
    "required": ["A", "B1", "B2", "C1", "C2"],
    "additionalProperties": False,
    "properties": {
        **{k: _MATRIX for k in ("A", "B1", "B2", "C1", "C2", "D11", "D12", "D21", "D22")},
        **{k: _NAMES for k in ("w", "u", "z", "y")},
        "cutting": {"type": "object", "additionalProperties": False,
                    "properties": {"w": {"type": "integer", "minimum": 0}, "z": {"type": "integer", "minimum": 0}}},
    },
}


class PlantSynthesizeRequest(SynthesizeOptions):
    """Design for a generalised plant given in the body (the example: LQR of a first-order lag, z = [x; u])."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{"method": "lqr", "plant": {
        "A": [[-1.0]], "B1": [[1.0]], "B2": [[1.0]], "C1": [[1.0], [0.0]], "C2": [[1.0]], "D12": [[0.0], [1.0]]}}]})

    plant: dict[str, Any] = Field(
        description='Generalised plant {"A", "B1", "B2", "C1", "C2", "D11", "D12", "D21", "D22"} (w, u inputs; z, y '
        'outputs); optional names "w", "u", "z", "y" and "cutting": {"w": i, "z": j} for bmax.',
        json_schema_extra=PLANT_SCHEMA)

    @field_validator("plant", mode="before")
    @classmethod
    def _size_first(cls, value: Any) -> Any:
        """413 on the decoded lengths (rows of A, B1, B2; columns of A, C1, C2) before any array is built."""
        check_state_dimensions(value, rows=("A", "B1", "B2"), columns=("A", "C1", "C2"), prefix="plant.")
        return value


Matrix = list[list[float]]


class ControllerMatrices(ResponseModel):
    """The controller, u = K y (static) or xk' = A xk + B y, u = C xk + D y (dynamic), in the model's units
    and seconds; ``inputs`` are the measurements y, ``outputs`` the control inputs u."""

    OMIT_WHEN_UNSET = frozenset({"K", "A", "B", "C", "D"})

    K: Matrix | None = Field(default=None, description="Static gain (n_u x n_y); state feedback only.")
    A: Matrix | None = Field(default=None, description="Controller state matrix (output feedback only).")
    B: Matrix | None = Field(default=None, description="Controller input matrix (output feedback only).")
    C: Matrix | None = Field(default=None, description="Controller output matrix (output feedback only).")
    D: Matrix | None = Field(default=None, description="Controller feedthrough (output feedback only).")
    inputs: list[str] = Field(description="Measurement names y (the controller's inputs).")
    outputs: list[str] = Field(description="Control input names u (the controller's outputs).")


class SynthesisCheck(ResponseModel):
    """One verified quantity: what was certified and what the closed loop achieves."""

    name: str = Field(description="stability, the objective (hinf, h2, bmax, ...) or a constraint name.")
    bound: float | None = Field(description="The certified bound (null for stability).")
    achieved: float | None = Field(description="The closed loop's value (stability: the largest Re p, 1/s).")
    ok: bool
    note: str = Field(description="Why a check failed (empty when it holds).")


class SynthesisMetrics(ResponseModel):
    """Closed-loop figures, computed independently of the LMIs (null where infinite or undefined)."""

    OMIT_WHEN_UNSET = frozenset({
        "hinf", "hinf_peak_frequency_rad_s", "h2", "control_hinf", "b_max", "chatter_frequency_rad_s", "b_max_unit",
        "b_max_note", "tool_mode_zeta", "tool_mode_frequency_rad_s", "peak_control_per_cutting_force",
        "tool_mode", "pitching_mode_zeta", "pitching_mode_frequency_rad_s", "pitching_mode", "limiting_mode", "modes",
    })

    hinf: float | None = Field(default=None, description="||T_zw||_inf.")
    hinf_peak_frequency_rad_s: float | None = Field(default=None, description="Frequency of the H-infinity peak, rad/s.")
    h2: float | None = Field(default=None, description="||T_zw||_2.")
    control_hinf: float | None = Field(default=None, description="||T_uw||_inf (control per disturbance).")
    b_max: float | None = Field(default=None, description="b_max of the closed-loop cutting channel, b_max_unit "
                                "(null: no stability limit, see b_max_note).")
    chatter_frequency_rad_s: float | None = Field(default=None, description="With b_max, rad/s.")
    b_max_unit: str | None = Field(default=None, description='Force per length of the model, e.g. "N/mm".')
    b_max_note: str | None = Field(default=None, description="Why b_max is null.")
    tool_mode_zeta: float | None = Field(
        default=None, description="Damping of the tool mode: the closed-loop continuation of the open-loop tool mode "
        "(null when it is ambiguous; tool_mode says why; docs/modes.md).")
    tool_mode_frequency_rad_s: float | None = Field(default=None, description="Its natural frequency, rad/s.")
    tool_mode: NamedModeRead | None = Field(default=None, description="The tool mode's identity.")
    pitching_mode_zeta: float | None = Field(default=None, description="Damping of the pitching mode's continuation.")
    pitching_mode_frequency_rad_s: float | None = Field(default=None, description="Its natural frequency, rad/s.")
    pitching_mode: NamedModeRead | None = Field(default=None, description="The pitching mode's identity.")
    limiting_mode: NamedModeRead | None = Field(
        default=None, description="The closed-loop mode nearest the chatter frequency (the one that sets b_max).")
    modes: list[NamedModeRead] | None = Field(default=None, description="Every closed-loop oscillating mode, named.")
    peak_control_per_cutting_force: float | None = Field(default=None, description="||T_u,w_cut||_inf (N per N).")


class ComparisonRow(ResponseModel):
    """A design in the comparison table (base PD, optimal-damping PD, this design)."""

    OMIT_WHEN_UNSET = frozenset({"note", "dK_D"})

    design: str = Field(description='"base PD", "optimal-damping PD" or the method.')
    b_max: float | None = Field(description="b_max of the cutting channel, the model's force per length.")
    tool_mode_zeta: float | None
    tool_mode_frequency_rad_s: float | None = Field(description="rad/s.")
    peak_control_per_cutting_force: float | None
    hinf: float | None = Field(description="||T_zw||_inf.")
    h2: float | None = Field(description="||T_zw||_2.")
    note: str | None = Field(default=None, description="What the row is.")
    dK_D: float | None = Field(default=None, description="Added derivative gain of the optimal-damping PD, the "
                               "model's force per velocity.")


class SynthesisConstraintsRead(ResponseModel):
    """The constraints the design met (defaults filled in)."""

    min_damping: float | None
    min_decay_rate: float | None = Field(description="1/s.")
    max_natural_frequency_rad_s: float | None
    max_control_gain: float | None
    max_control_hinf: float | None
    max_hinf: float | None


class LqrCheck(ResponseModel):
    """The LMI state-feedback gain against the Riccati solution (lqr only)."""

    K_riccati: Matrix
    K_lmi: Matrix
    relative_difference: float | None
    convention: str = Field(description='"u = K x".')


class BmaxDesignNote(ResponseModel):
    """How a bmax design was found (bmax only)."""

    lmi_optimum_b: float | None = Field(description="b of the LMI start.")
    starts: int = Field(description="Starting gains refined.")
    note: str


class SynthesisRead(ResponseModel):
    """A verified design, stored as a controller."""

    OMIT_WHEN_UNSET = frozenset({"lqr", "bmax"})

    controller_id: int = Field(description="The stored controller (GET /api/v1/controllers/{id}).")
    model_id: int | None = Field(description="The model designed for (null for a generalised plant).")
    method: str = Field(description="hinf, h2, lqr, mixed or bmax.")
    structure: str = Field(description="state_feedback (static gain K on the measurements) or output_feedback.")
    controller: ControllerMatrices
    optimum: float | None = Field(description="The LMI optimum (before back-off), original units.")
    bound: float | None = Field(description="The certified bound (gamma, H2 norm, or b_max guaranteed).")
    achieved: float | None = Field(description="The objective for the closed loop, computed independently.")
    verified: bool = Field(description="Every check holds.")
    reason: str = Field(description="Why verification failed (empty when verified).")
    solver: str
    solver_status: str
    checks: list[SynthesisCheck]
    closed_loop_poles: list[list[float]] = Field(description="[real, imag] of every closed-loop pole, 1/s.")
    metrics: SynthesisMetrics
    comparison: list[ComparisonRow] = Field(description="base PD, optimal-damping PD and this design (empty for a "
                                            "generalised plant without a cutting channel).")
    constraints: SynthesisConstraintsRead
    scaling: str = Field(description="How the plant was scaled before the LMIs.")
    timings_s: dict[str, float] = Field(description="Seconds per stage (lmi, verify, riccati, total).")
    lqr: LqrCheck | None = Field(default=None, description="lqr only.")
    bmax: BmaxDesignNote | None = Field(default=None, description="bmax only.")


class ControllerRead(ResponseModel):
    """A stored controller with its matrices and design report."""

    id: int = Field(description="Controller id.")
    name: str
    kind: str = Field(description="static or dynamic.")
    method: str
    model_id: int | None = Field(description="The model it was designed for.")
    n_states: int = Field(description="Controller states (0 for a static gain).")
    inputs: list[str] = Field(description="Measurement names y.")
    outputs: list[str] = Field(description="Control input names u.")
    controller: ControllerMatrices
    result: dict[str, Any] = Field(description="The design report as returned by synthesize (SynthesisRead without "
                                   "controller_id and model_id).")
    description: str
