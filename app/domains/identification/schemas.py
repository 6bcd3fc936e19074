"""Bodies of ``POST /api/v1/measurements/{id}/identify`` and ``/compare``."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, StrictInt

from app.domains.diagnosis.schemas import UnitsCheckRead
from app.domains.models.schemas import ModelDetail
from app.domains.responses import ChannelRef, ResponseModel
from app.domains.validation import MAX_ID, Text


class IdentifyRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")

    order: StrictInt | Literal["auto"] = Field(
        description="Number of states, or 'auto' to try orders 1..max_order and keep the lowest information "
        "criterion against the noise level.")
    outputs: list[str] | None = Field(default=None, description="Measured outputs to fit (all when omitted).")
    inputs: list[str] | None = Field(default=None, description="Measured inputs to fit (all when omitted).")
    omega_min_rad_s: float | None = Field(default=None, description="Lower end of the fitted band, rad/s.")
    omega_max_rad_s: float | None = Field(default=None, description="Upper end of the fitted band, rad/s.")
    weighting: Literal["auto", "std", "relative", "estimated", "none"] = Field(
        default="auto", description="auto: the std column, else coherence, else relative to |G| (1 % floor); "
        "estimated: 1/sigma of the noise estimated from the data; none: unweighted.")
    state_form: Literal["modal", "measured_outputs"] = Field(
        default="modal", description="measured_outputs: states = the outputs and C = I (eq. 5.19/5.20); needs the "
        "order to equal the number of outputs.")
    velocity_outputs: bool = Field(
        default=False, description="Add outputs d<name> = C A x (relative degree two, C B = 0).")
    relative_degree: Literal[1, 2] | None = Field(
        default=None, description="1: strictly proper (default); 2: C B = 0 (implied by velocity_outputs).")
    max_order: StrictInt | None = Field(
        default=None, ge=1, description="Highest order 'auto' tries (default 20; at most HILSTAB_MAX_IDENTIFY_ORDER).")
    criterion: Literal["bic", "aic"] = Field(default="bic", description="Information criterion for 'auto'.")
    excitation_level: float | None = Field(
        default=None, description="Which excitation level to fit, for a measurement with several.")
    n_averages: float | None = Field(
        default=None, gt=0, description="Averages behind the coherence column, for the noise level.")
    name: Text | None = Field(default=None, max_length=200, description="Name of the stored model.")
    run_as_job: bool = Field(default=False, description="Run as a background job: 202 with the job "
                             "(GET /api/v1/jobs/{id} for progress and the result).")


class ChannelFit(ResponseModel):
    """Fit figures of one (output, input) channel (null where a figure is not finite)."""

    output: str
    input: str
    nrmse: float | None = Field(description="sqrt(sum |e|^2 / sum |G_meas|^2).")
    fit_percent: float | None = Field(description="100 (1 - ||e|| / ||G_meas - mean||).")
    db_rms: float | None = Field(description="RMS magnitude error, dB.")
    phase_rms_deg: float | None = Field(description="RMS wrapped phase error, degrees.")


class IdentifiedPole(ResponseModel):
    """A pole pair (or real pole) of the identified model."""

    omega_n_rad_s: float = Field(description="Natural frequency, rad/s.")
    zeta: float = Field(description="Damping ratio (1 for a real pole).")
    real: bool = Field(description="True for a real pole.")
    re: float = Field(description="Real part, 1/s.")
    im: float = Field(description="Imaginary part (>= 0), rad/s.")


class NoiseEstimate(ResponseModel):
    """The noise level the fit is judged against."""

    level: float | None = Field(description="Relative noise level (NRMSE the noise alone gives).")
    level_abs: float | None = Field(description="RMS noise in the measurement's units.")
    per_channel: list[float | None] = Field(description="Relative level per channel.")
    source: str = Field(description="std, coherence or estimated.")
    model: str = Field(description="How sigma depends on |G| (e.g. proportional).")
    n_averages: float | None = Field(description="Averages behind the coherence column.")
    n_averages_estimated: bool = Field(description="n_averages was inferred from the data.")


class OrderCandidate(ResponseModel):
    """One order tried by automatic order selection."""

    order: int
    n_params: int
    nrmse: float | None
    chi2_per_dof: float | None
    aic: float | None
    bic: float | None
    converged: bool
    error: str | None = Field(description="Why this order failed (null when it fitted).")


class FitReport(ResponseModel):
    """How well the identified model fits the measurement, and how it was found."""

    order: int = Field(description="Number of states.")
    nrmse: float | None = Field(description="sqrt(sum |e|^2 / sum |G_meas|^2) over the fitted channels and band.")
    fit_percent: float | None = Field(description="100 (1 - ||e|| / ||G_meas - mean||).")
    db_rms: float | None = Field(description="RMS magnitude error, dB.")
    phase_rms_deg: float | None = Field(description="RMS wrapped phase error, degrees.")
    per_channel: list[ChannelFit]
    poles: list[IdentifiedPole] = Field(description="Sorted by natural frequency, one per pair or real pole.")
    n_params: int = Field(description="Free real parameters.")
    n_data: int = Field(description="Real data values (2 per complex point).")
    aic: float | None
    bic: float | None
    chi2_per_dof: float | None = Field(description="About 1 when the misfit is the noise.")
    iterations: int = Field(description="Nonlinear least-squares iterations.")
    converged: bool
    weighting: str = Field(description="Weighting used: std, coherence, relative or none.")
    noise_level: float | None = Field(description="= noise.level.")
    noise: NoiseEstimate
    warnings: list[str] = Field(description="What the report is not sure of, in words.")
    state_form: str = Field(description="modal or measured_outputs.")
    relative_degree: int = Field(description="1 or 2.")
    band_rad_s: list[float] = Field(min_length=2, max_length=2, description="[low, high] of the fitted band, rad/s.")
    criterion: str = Field(description="bic or aic.")
    candidates: list[OrderCandidate] = Field(description="Every order tried with order 'auto' (else empty).")
    units: dict[str, str] | None = Field(default=None, description="The units the model is fitted in (the "
                                         "measurement's declared units).")
    units_check: UnitsCheckRead | None = Field(default=None, description="The units check (issue 13).")

    OMIT_WHEN_UNSET = frozenset({"units", "units_check"})


class IdentifyRead(ResponseModel):
    """The stored identified model and its fit report."""

    model_id: int = Field(description="Id of the stored model (source identified, measurement_id = the measurement).")
    model: ModelDetail
    fit: FitReport


class CompareRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")

    model_ids: list[Annotated[StrictInt, Field(ge=1, le=MAX_ID)]] = Field(
        min_length=1, max_length=20, description="Stored models to compare.")
    outputs: list[str] | None = Field(default=None, description="Restrict to these outputs.")
    inputs: list[str] | None = Field(default=None, description="Restrict to these inputs.")
    omega_min_rad_s: float | None = Field(default=None, description="Lower end of the band, rad/s.")
    omega_max_rad_s: float | None = Field(default=None, description="Upper end of the band, rad/s.")
    excitation_level: float | None = Field(default=None, description="Which excitation level, if several.")


class ModelFit(ResponseModel):
    """One compared model's fit figures."""

    name: str = Field(description="The model's name.")
    model_id: int
    n_params: int | None = Field(description="Free parameters (known for identified models), for aic/bic.")
    nrmse: float | None
    fit_percent: float | None
    db_rms: float | None = Field(description="dB.")
    phase_rms_deg: float | None = Field(description="degrees.")
    per_channel: list[ChannelFit]
    n_data: int = Field(description="Real data values (2 per complex point).")
    aic: float | None
    bic: float | None
    chi2: float | None = Field(description="sum |e / sigma|^2 (null without a noise estimate).")
    chi2_per_dof: float | None
    noise_nrmse: float | None = Field(description="NRMSE the noise alone would give.")
    units_check: UnitsCheckRead | None = Field(default=None, description="This model's units check (issue 13).")

    OMIT_WHEN_UNSET = frozenset({"units_check"})


class BodeCurve(ResponseModel):
    """Magnitude and unwrapped phase on the overlay's frequencies."""

    magnitude: list[float] = Field(description="|G|, the measurement's units.")
    magnitude_db: list[float] = Field(description="20 log10 |G|.")
    phase_deg: list[float] = Field(description="Unwrapped phase, degrees.")


class NamedBodeCurve(BodeCurve):
    name: str = Field(description="The model's name.")


class OverlayChannel(ResponseModel):
    output: str
    input: str
    measured: BodeCurve
    models: list[NamedBodeCurve] = Field(description="One per compared model, in request order.")


class Overlay(ResponseModel):
    """Bode data of the measurement and each model."""

    omega_rad_s: list[float] = Field(description="rad/s.")
    channels: list[OverlayChannel]


class CompareRead(ResponseModel):
    """Fit figures of several stored models on one measurement."""

    measurement_id: int
    channels: list[ChannelRef] = Field(description="The (output, input) channels every model shares.")
    band_rad_s: list[float] = Field(min_length=2, max_length=2, description="[low, high] of the band, rad/s.")
    noise_level: float | None = Field(description="Relative noise level of the data (NRMSE of the noise alone).")
    best: str = Field(description="Name of the model with the lowest NRMSE.")
    models: list[ModelFit]
    overlay: Overlay
    units_check: UnitsCheckRead | None = Field(default=None, description="The first model whose units disagree "
                                               "with the measurement's, else the first model's check (issue 13).")

    OMIT_WHEN_UNSET = frozenset({"units_check"})
