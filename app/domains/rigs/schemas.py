"""Request and response bodies of ``/api/v1/rigs`` and ``/api/v1/rig-presets``.

The rig document itself is validated by the engine (``RigDescription.from_dict``), which
names the JSON path at fault (``segments[3].length_m``); the schemas here only fix the
top-level shape so that the OpenAPI document shows it.
"""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any

from pydantic import AfterValidator, BaseModel, ConfigDict, Field

from app.domains.responses import ResponseModel
from app.domains.validation import MAX_ID, JSONObject, Text, no_nul_anywhere

#: A JSON list whose strings contain no NUL (PostgreSQL cannot store U+0000 in JSON).
JSONList = Annotated[list[Any], AfterValidator(no_nul_anywhere)]


class RigCreate(BaseModel):
    """A rig description (SI units), or ``{"preset": "seed-rig"}`` to store a shipped preset."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{"preset": "seed-rig",
                                                                               "name": "example-rig"}]})

    preset: Text | None = Field(default=None, description="Store this shipped preset (the other fields override it).")
    name: Text | None = Field(default=None, max_length=200, description="Rig name.")
    description: Text | None = Field(default=None, max_length=20_000)
    assumptions: list[Text] | None = Field(default=None, description="Modelling assumptions, one per entry.")
    units: dict[Text, Text] | None = Field(default=None, description='Must be {"length": "m", "force": "N", "time": "s"}.')
    materials: JSONObject | None = Field(
        default=None, description='{"steel": {"E_Pa": 2.1e11, "density_kg_per_m3": 7850}, ...}')
    segments: JSONList | None = Field(
        default=None, description="From the base: {part, symbol, length_m, elements, material, section: "
        '{b_m, h_m, bending_side: "b"|"h"} or {area_m2, I_m4}}.')
    support: JSONObject | None = Field(
        default=None, description='{"type": "clamped"} or {"type": "springs", "k_translational_N_per_m", '
        '"k_rotational_Nm_per_rad"}.')
    damping: JSONObject | None = Field(
        default=None, description='{"type": "rayleigh", "alpha_per_s", "beta_s"} or {"type": "modal", '
        '"modes": [{"mode", "zeta"}], "other_zeta"}.')
    actuators: JSONList | None = Field(
        default=None, description='{name, input, position: {node} | {distance_m}, ks_N_per_m, controller: '
        '"pd"|"cancelled", kp_N_per_m, kd_Ns_per_m, tau_D_s}.')
    sensors: JSONList | None = Field(
        default=None, description='{output, position, quantity: "displacement"|"velocity"}.')
    mode_criterion: JSONObject | None = Field(
        default=None, description="{base_parts, tool_parts, min_energy_share}: how modes are named.")


class RigVersion(ResponseModel):
    """One stored version of a rig."""

    id: int = Field(description="Rig (version) id.")
    version: int = Field(description="1, 2, ... within the lineage.")
    created_at: datetime


class RigSummary(ResponseModel):
    """A stored rig version without its document."""

    id: int = Field(description="Rig (version) id.")
    lineage: str = Field(description="Shared by all versions of one rig.")
    version: int = Field(description="Version within the lineage (calibration adds one).")
    name: str
    description: str
    created_at: datetime
    n_versions: int = Field(description="Versions stored in this lineage.")


class RigRead(RigSummary):
    """A rig version with its document and every version of the rig."""

    document: dict[str, Any] = Field(description="The validated rig description (SI; the RigCreate fields, "
                                     "defaults filled in).")
    versions: list[RigVersion] = Field(description="Every version of this rig, oldest first.")


class RigList(ResponseModel):
    """One page of rigs, oldest first."""

    items: list[RigSummary]
    total: int = Field(description="Number of rigs matching the filters (all pages).")
    limit: int = Field(description="Page size.")
    offset: int = Field(description="Rigs skipped.")


class ModeRead(ResponseModel):
    """A mode of the built rig (closed loop, eq. 5.9)."""

    index: int = Field(description="1-based, by natural frequency.")
    omega_n_rad_s: float = Field(description="Natural frequency, rad/s.")
    zeta: float = Field(description="Damping ratio.")
    kind: str = Field(description="pitching, tool_bending or other (see mode_criterion).")
    pole_real: float = Field(description="Real part of the pole, 1/s.")
    pole_imag: float = Field(description="Imaginary part of the pole (> 0), rad/s.")
    base_energy_share: float = Field(description="Share of the mode's strain energy in the base parts (0-1).")
    tool_energy_share: float = Field(description="Share of the mode's strain energy in the tool parts (0-1).")


class BuildRead(ResponseModel):
    """The closed-loop FE model of a rig version: sizes, natural frequencies and named modes."""

    model_id: int = Field(description="The stored closed-loop model (source fe, rig_id = this rig).")
    rig_id: int = Field(description="The rig version built.")
    n_states: int = Field(description="States of the closed loop (structure + controllers).")
    n_structural_states: int = Field(description="2 x the free degrees of freedom.")
    n_controller_states: int = Field(description="One derivative-filter state per PD actuator.")
    natural_frequencies_rad_s: list[float] = Field(description="Of the oscillatory modes, ascending, rad/s.")
    damping_ratios: list[float] = Field(description="Damping ratio of each of those modes.")
    modes: list[ModeRead]
    real_poles_per_s: list[float] = Field(description="Real (non-oscillatory) poles, 1/s.")
    pitching_mode_index: int | None = Field(description="Index of the pitching mode (null when none is found).")
    tool_mode_index: int | None = Field(description="Index of the tool bending mode (null when none is found).")
    kd_base_Ns_per_m: float | None = Field(description="K_D of the first PD actuator, N s/m (null without one).")
    reused: bool = Field(description="True when this rig version had been built before and its model is returned.")


class ModeShapeRead(ModeRead):
    """A mode with its shape along the beam (Fig. 5.5)."""

    positions_m: list[float] = Field(description="Node positions from the base, m.")
    deflection: list[float] = Field(description="Per node, scaled so that max |deflection| = 1.")
    slope_per_m: list[float] = Field(description="Rotation per node in the same scaling, 1/m.")


class ModeCriterionRead(ResponseModel):
    """How modes are named from their strain-energy shares."""

    base_parts: list[str] = Field(description="Segment parts counted as the base.")
    tool_parts: list[str] = Field(description="Segment parts counted as the tool.")
    min_energy_share: float = Field(description="Share above which a mode is named for the part.")


class ModesRead(ResponseModel):
    """The first modes of a built rig with their shapes."""

    rig_id: int
    count: int = Field(description="Modes returned (at most the modes the model has).")
    mode_criterion: ModeCriterionRead
    modes: list[ModeShapeRead]


class CalibrateRequest(BaseModel):
    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{
        "targets": {"natural_frequencies_rad_s": [300.0]},
        "parameters": [{"path": "materials.steel.E_Pa", "lower": 1.5e11, "upper": 2.5e11}], "max_evaluations": 50}]})

    targets: JSONObject | None = Field(
        default=None,
        description='{"natural_frequencies_rad_s": [204, 546] or [{"mode", "value", "weight"}], '
        '"damping_ratios": [...], "mode_shape_points": [{"mode", "position", "value"}]}; modes are numbered as '
        "in this rig version. Give targets or measurement_id.")
    measurement_id: int | None = Field(
        default=None, ge=1, le=MAX_ID, description="Calibrate to this stored measured FRF instead of modal targets: "
        "the parameters are fitted to every shared channel, weighted by the measurement's noise (issue 13).")
    parameters: list[JSONObject | str] = Field(
        description='[{"path": "materials.aluminium.E_Pa", "lower": 6.6e10, "upper": 7.7e10}, ...]; with '
        'measurement_id also plain paths ["materials.aluminium.E_Pa", "actuators[0].kd_Ns_per_m"].')
    bounds: dict[str, list[float]] | None = Field(
        default=None, description='With measurement_id: {path: [lower, upper]} (SI; default a factor 2 either way).')
    n_averages: int | None = Field(default=None, ge=1, description="With measurement_id: averages behind a "
                                   "coherence column.")
    regularisation: float = Field(default=0.0, ge=0.0, description="Pull towards the current values.")
    max_evaluations: int = Field(default=200, ge=1, le=2000, description="Most model builds.")


class FittedParameterRead(ResponseModel):
    """A fitted rig parameter."""

    path: str = Field(description='JSON path in the rig document, e.g. "materials.al.E_Pa".')
    initial: float = Field(description="Value before the fit, in the parameter's SI unit.")
    value: float = Field(description="Fitted value, same unit.")
    lower: float = Field(description="Lower bound, same unit.")
    upper: float = Field(description="Upper bound, same unit.")
    at_bound: bool = Field(description="The fitted value sits on a bound.")
    sensitivities: dict[str, float] = Field(
        description="Normalised sensitivity d log(target) / d log(parameter), keyed by target label.")
    std: float | None = Field(default=None, description="FRF calibration: standard deviation, same unit (null when "
                              "the data do not determine it).")
    ci95_low: float | None = Field(default=None, description="FRF calibration: lower end of the 95 % interval.")
    ci95_high: float | None = Field(default=None, description="FRF calibration: upper end of the 95 % interval.")
    relative_change: float | None = Field(default=None, description="FRF calibration: value / initial - 1.")

    OMIT_WHEN_UNSET = frozenset({"std", "ci95_low", "ci95_high", "relative_change"})


class TargetPosition(ResponseModel):
    """Where a mode-shape target is: a node number or a distance from the base."""

    OMIT_WHEN_UNSET = frozenset({"node", "distance_m"})

    node: int | None = Field(default=None, description="Node number (0 at the base).")
    distance_m: float | None = Field(default=None, description="Distance from the base, m.")


class TargetResidualRead(ResponseModel):
    """One target and the calibrated model's value."""

    OMIT_WHEN_UNSET = frozenset({"position"})

    kind: str = Field(description="natural_frequency (rad/s), damping_ratio or mode_shape.")
    mode: int = Field(description="Mode number in this rig version.")
    target: float = Field(description="Target value (rad/s for frequencies).")
    model: float = Field(description="The calibrated model's value.")
    residual: float = Field(description="model - target.")
    relative: float = Field(description="Weighted relative residual.")
    label: str = Field(description='e.g. "mode 1 natural_frequency".')
    position: TargetPosition | None = Field(default=None, description="mode_shape targets only.")


class MatchedMode(ResponseModel):
    """Which model mode a target mode was matched to (by MAC)."""

    target_mode: int
    model_mode: int
    mac: float = Field(description="Modal assurance criterion (0-1).")


class CorrelationRead(ResponseModel):
    """Correlations of the fitted parameters' estimates."""

    parameters: list[str] = Field(description="Row and column order.")
    matrix: list[list[float]] = Field(description="Correlation coefficients, in [-1, 1].")


class ConfoundedRead(ResponseModel):
    """Two parameters the data cannot tell apart."""

    parameters: list[str]
    correlation: float


class FrfFitRead(ResponseModel):
    """How the rig fits the measured FRF before and after the calibration (issue 13)."""

    nrmse_before: float = Field(description="NRMSE of the rig as it was.")
    nrmse_after: float = Field(description="NRMSE of the calibrated rig.")
    chi_square_before: float = Field(description="Sum of |residual / sigma|^2 before.")
    chi_square_after: float
    n_points: int = Field(description="Complex points compared (all shared channels).")
    noise_source: str = Field(description="std, coherence or estimated.")
    noise_scale: float = Field(description="Factor on the covariance (reduced chi-square when the noise was "
                               "estimated, else 1).")
    correlation: CorrelationRead
    confounded: list[ConfoundedRead] = Field(description="Pairs correlated beyond 0.99 (only a combination is "
                                             "determined, e.g. K_P and k_s).")
    warnings: list[str]
    units_check: dict[str, Any] = Field(description="The units check of the rig's model against the measurement.")


class CalibrateRead(ResponseModel):
    """The calibrated rig, stored as a new version, and the fit."""

    rig: RigRead = Field(description="The new version, stored; the calibrated one is kept.")
    previous_rig_id: int = Field(description="The version calibrated.")
    parameters: list[FittedParameterRead]
    residuals: list[TargetResidualRead]
    matched_modes: list[MatchedMode]
    cost: float = Field(description="Final least-squares cost.")
    n_evaluations: int = Field(description="Model builds used.")
    converged: bool
    message: str = Field(description="The optimiser's stopping message.")
    frf_fit: FrfFitRead | None = Field(default=None, description="Calibration from a measured FRF only.")

    OMIT_WHEN_UNSET = frozenset({"frf_fit"})


class PresetRead(ResponseModel):
    """A shipped rig preset."""

    name: str
    description: str
    document: dict[str, Any] = Field(description="The rig description (SI), as POST /rigs accepts it.")


class PresetList(ResponseModel):
    items: list[PresetRead]
