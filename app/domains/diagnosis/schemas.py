"""Bodies of ``POST /api/v1/models/{id}/diagnose``."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from app.domains.analyses.schemas import AnalysisMeta
from app.domains.responses import ChannelRef, ResponseModel
from app.domains.validation import MAX_ID
from app.engine.diagnose import ALL_KINDS


class DiagnoseRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")

    measurement_id: int = Field(ge=1, le=MAX_ID, description="The stored measurement to compare the model with.")
    effects: list[str] | None = Field(
        default=None, description=f"Effect kinds the search may use (all when omitted): {', '.join(ALL_KINDS)}.")
    max_effects: int | None = Field(default=None, description="Most effects to accept (default 4, at most 8).")
    n_averages: int | None = Field(
        default=None, description="Averages behind the measurement's coherence column (to turn coherence into a "
        "noise level); without a std column or this, the noise level is estimated from the data.")
    pade_order: int = Field(default=4, description="Order of the Pade approximant of each delay in the stored "
                            "augmented model (the exact delay is kept in its meta).")
    rig_parameters: list[str] | None = Field(
        default=None, description="For a model built from a stored rig: JSON paths of the rig parameters "
        "parameter_error may move (default: the materials' E_Pa and the actuators' ks/kp/kd).")
    name: str | None = Field(default=None, max_length=200, description="Name of the stored augmented model.")
    run_as_job: bool = Field(default=False, description="Run as a background job: 202 with the job "
                             "(GET /api/v1/jobs/{id} for progress and the result).")


#: A JSON scalar of an effect's parameters (a name, a number, a flag).
Scalar = bool | int | float | str | None


class UnitsCheckRead(ResponseModel):
    """Do the model and the measurement agree in units? Checked before any comparison (issue 13)."""

    consistent: bool = Field(description="False when the data look like the model in other units.")
    factor: float = Field(description="Measured / model response on every channel: a power of 1000, or 1.")
    frequency_factor: float = Field(description="True / declared frequency of the measurement axis: 2 pi when "
                                    "Hz were read as rad/s, 1 / (2 pi) the other way, else 1.")
    fitted_factor: float | None = Field(description="The least-squares common factor measured / model.")
    model_units: dict[str, str] = Field(description="The model's declared units.")
    measurement_units: dict[str, str] = Field(description="The measurement's declared units.")
    likely_measurement_units: dict[str, str] | None = Field(
        description='The units the measurement is likely in (changed keys only), e.g. {"length": "mm"}.')
    likely_model_units: dict[str, str] | None = Field(
        description="The units the model's matrices are likely in, when no measurement unit explains the factor.")
    alternatives: list[dict[str, str]] = Field(description="Other unit sets giving the same factor.")
    nrmse_as_declared: float | None = Field(description="NRMSE of the model as declared.")
    nrmse_corrected: float | None = Field(description="NRMSE with the units corrected.")
    message: str = Field(description="The finding in words; starts with 'units mismatch' when inconsistent.")
    fix: str | None = Field(description="What to change, e.g. --units '{\"length\": \"mm\"}'.")
    reference: str | None = Field(description="model, or null when there was no model to check against.")


class ChannelFitRead(ResponseModel):
    """Fit figures of one (output, input) channel (null where a figure is not finite)."""

    OMIT_WHEN_UNSET = frozenset({"excitation_level"})

    output: str
    input: str
    nrmse: float | None = Field(description="sqrt(sum |e|^2 / sum |G_meas|^2).")
    fit_percent: float | None = Field(description="100 (1 - ||e|| / ||G_meas - mean||).")
    db_rms: float | None = Field(description="RMS magnitude error, dB.")
    phase_rms_deg: float | None = Field(description="RMS wrapped phase error, degrees.")
    excitation_level: float | None = Field(default=None, description="The level (only with several levels).")


class ErrorFigures(ResponseModel):
    """How far a response is from the measurement, over every shared channel and level."""

    nrmse: float | None = Field(description="sqrt(sum |e|^2 / sum |G_meas|^2) over all channels.")
    fit_percent: float | None = Field(description="100 (1 - ||e|| / ||G_meas - mean||).")
    db_rms: float | None = Field(description="RMS magnitude error, dB.")
    phase_rms_deg: float | None = Field(description="RMS wrapped phase error, degrees.")
    per_channel: list[ChannelFitRead] | None = Field(
        default=None, description="Per channel (and level); absent in an effect's error_after.")

    OMIT_WHEN_UNSET = frozenset({"per_channel"})


class ResidualTest(ResponseModel):
    """Is the residual (measured - model) explained by the noise? chi-square size and whiteness tests."""

    statistic: float | None = Field(description="chi-square per degree of freedom (about 1 for noise).")
    p_value: float | None = Field(description="Of the size test.")
    whiteness_p_value: float | None = Field(description="Of the whiteness (run) test.")
    explained: bool = Field(description="True when the residual is noise at significance alpha.")
    chi_square: float | None = Field(description="Sum of |residual / sigma|^2.")
    dof: int = Field(description="Degrees of freedom (2 per complex point).")
    whiteness_z: float | None = Field(description="z statistic of the whiteness test.")
    alpha: float = Field(description="Significance level.")


class NoiseRead(ResponseModel):
    """The noise level the residual is judged against."""

    source: str = Field(description="std, coherence or estimated.")
    nrmse: float | None = Field(description="NRMSE the noise alone gives.")
    sigma_rms: float | None = Field(description="RMS of the per-point sigma, in the measurement's units.")
    estimate_dof: float | None = Field(description="Degrees of freedom of the estimate (null when not estimated).")


class ParameterSpread(ResponseModel):
    """Standard deviation and 95 % interval of a parameter (delta method)."""

    OMIT_WHEN_UNSET = frozenset({"ci95_low", "ci95_high"})

    std: float | None = Field(description="Standard deviation, in the parameter's unit.")
    ci95_low: float | None = Field(default=None, description="Lower end of the 95 % interval.")
    ci95_high: float | None = Field(default=None, description="Upper end of the 95 % interval.")


class EffectRead(ResponseModel):
    """An accepted effect."""

    kind: str = Field(description="time_delay, actuator_lag, sensor_lag, input_gain, sensor_gain, unmodeled_mode, "
                      "mode_shift, parameter_error, mode_participation or nonlinearity.")
    parameters: dict[str, Scalar | list[dict[str, Scalar]] | dict[str, Scalar]] = Field(
        description="By kind, e.g. time_delay {tau_s, input}, sensor_gain {output, gain}, actuator_lag {input, "
        "bandwidth_rad_s}, unmodeled_mode {omega_rad_s, zeta, residues [{output, input, real, imag}]}, mode_shift, "
        "parameter_error {parameter, value, initial_value, ...}, mode_participation {mode_index, omega_rad_s, zeta, "
        "input_participation {input: ratio}, output_participation {output: ratio}, gauge_input}, nonlinearity "
        "{mode_index, quantity, trend, slope_per_unit_level, omega_model_rad_s, per_level [{excitation_level, "
        "omega_rad_s, zeta}]}.")
    confidence: dict[str, ParameterSpread | list[dict[str, ParameterSpread]]] = Field(
        description="Per numeric parameter its spread; nonlinearity: per_level [{omega_rad_s, zeta}] spreads.")
    evidence: str = Field(description="Why it was accepted, in words.")
    error_after: ErrorFigures = Field(description="Error figures with the effects up to this one.")
    chi_square_improvement: float | None
    n_params: int = Field(description="Parameters the effect adds.")
    p_value: float | None = Field(description="Of the likelihood-ratio test.")
    score: float | None = Field(description="BIC score (higher is better).")
    equivalent_to: list[str] = Field(description="Effects that explain the data equally well.")
    realised: bool = Field(description="True when the augmented model contains it (nonlinearity is not realised).")


class RejectedEffect(ResponseModel):
    """A candidate effect that was not accepted."""

    OMIT_WHEN_UNSET = frozenset({"level_dependence_p_value"})

    kind: str
    parameters: dict[str, Scalar | list[dict[str, Scalar]] | dict[str, Scalar]]
    score: float | None = Field(description="BIC score.")
    chi_square_improvement: float | None
    n_params: int
    p_value: float | None
    round: int = Field(description="Search round (1-based).")
    reason: str | None = Field(description="Why it was rejected.")
    level_dependence_p_value: float | None = Field(default=None, description="nonlinearity candidates only.")


class DiagnosisPole(ResponseModel):
    """A pole in the band with its natural frequency and damping."""

    real: float = Field(description="1/s.")
    imag: float = Field(description="rad/s.")
    omega_rad_s: float = Field(description="Natural frequency |p|, rad/s.")
    zeta: float = Field(description="Damping ratio.")


class ImpactRead(ResponseModel):
    """What the effects change: b_max (eq. 5.2) and the poles in the band, before and after."""

    OMIT_WHEN_UNSET = frozenset({"chatter_frequency_before_rad_s", "chatter_frequency_after_rad_s"})

    b_max_before: float | None = Field(description="b_max of the model, its force per length (null: see b_max_note).")
    b_max_after: float | None = Field(description="b_max of the augmented model.")
    poles_before: list[DiagnosisPole] = Field(description="Poles up to poles_band_rad_s.")
    poles_after: list[DiagnosisPole]
    n_states_before: int
    n_states_after: int
    poles_band_rad_s: float = Field(description="Twice the top measured frequency, rad/s.")
    b_max_channel: ChannelRef
    b_max_note: str | None = Field(description="Why a b_max is null.")
    chatter_frequency_before_rad_s: float | None = Field(default=None, description="With b_max_before, rad/s.")
    chatter_frequency_after_rad_s: float | None = Field(default=None, description="With b_max_after, rad/s.")


class AugmentationRead(ResponseModel):
    """How the augmented model realises the effects."""

    input_delays_s: dict[str, float] = Field(description="Exact delay per input, s.")
    pade_order: int = Field(description="Order of each delay's Pade approximant.")
    pade_max_phase_error_deg: float | None = Field(description="Largest phase error of the approximants in the band.")
    n_states: int
    left_out: list[str] = Field(description="Effects with no linear realisation.")


class DiagnosisRead(ResponseModel):
    """The diagnosis report (issue 6 contract)."""

    OMIT_WHEN_UNSET = frozenset({"augmentation", "units_check"})

    noise_level: float | None = Field(description="NRMSE the noise alone gives: sqrt(sum sigma^2 / sum |G_meas|^2).")
    noise_source: str = Field(description="std, coherence or estimated.")
    noise: NoiseRead
    residual_test: ResidualTest = Field(description="Of the model as stored.")
    residual_test_after: ResidualTest = Field(description="After the accepted effects.")
    error_before: ErrorFigures
    effects: list[EffectRead] = Field(description="Accepted effects, in order; empty when the residual is noise.")
    rejected: list[RejectedEffect] = Field(description="Candidates not accepted, with score and reason.")
    dropped: list[RejectedEffect] = Field(
        default_factory=list, description="Accepted effects dropped by the re-test after a later joint refit "
        "(no longer significant once the others were refitted); also listed in rejected.")
    error_after: ErrorFigures
    augmented_model_id: int | None = Field(description="The stored augmented model, or null when nothing was added.")
    impact: ImpactRead
    verdict: str = Field(description="The conclusion in words.")
    stop_reason: str = Field(description="Why the search stopped.")
    shared_channels: list[ChannelRef] = Field(description="Channels the model and the measurement share.")
    levels: list[float | None] = Field(description="Excitation levels compared.")
    notes: list[str]
    augmentation: AugmentationRead | None = Field(default=None, description="Present when an augmented model was built.")
    units_check: UnitsCheckRead | None = Field(
        default=None, description="The units check made before the comparison (absent in reports stored before it).")
    analysis: AnalysisMeta = Field(description="Stored-analysis metadata (id, cached, duration_ms).")
