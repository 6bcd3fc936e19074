"""Bodies of ``POST /api/v1/models/{id}/reduce``."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from app.domains.models.schemas import ModelDetail
from app.domains.responses import ResponseModel
from app.domains.validation import Text


class ReduceRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")

    radius_rad_s: float = Field(default=700.0, description="Keep the modes with |lambda| <= radius (eq. 5.12).")
    method: Literal["modal", "modal_dc", "balanced"] = Field(
        default="modal", description="modal truncation, modal with static (DC) correction, or balanced truncation.")
    states_as_outputs: list[str] | None = Field(
        default=None, description="Outputs to become the states (eq. 5.13), e.g. [y_a, y_t, dy_a, dy_t]; as many as "
        "the reduced model has states.")
    band_rad_s: float | None = Field(default=None, description="Band of the error report (default: the radius).")
    name: Text | None = Field(default=None, max_length=200, description="Name of the stored model.")


class ChannelError(ResponseModel):
    """Relative error of one (output, input) channel of the reduced model inside the band."""

    output: str
    input: str
    max_relative: float | None = Field(description="max |G_red - G| / |G| over the band.")
    rms_relative: float | None = Field(description="RMS of |G_red - G| / |G| over the band.")
    max_relative_to_peak: float | None = Field(description="max |G_red - G| / max |G|.")


class ErrorReport(ResponseModel):
    """The reduced model against the full one inside the band."""

    band_rad_s: float = Field(description="Upper end of the band, rad/s.")
    n_frequencies: int = Field(description="Frequencies compared.")
    channels: list[ChannelError]


class ReduceRead(ResponseModel):
    """The stored reduced model and how well it matches the full one."""

    model: ModelDetail = Field(description="The stored reduced model (source reduced, parent_id = the full model).")
    error_report: ErrorReport
    method: str = Field(description="modal, modal_dc or balanced.")
    radius_rad_s: float = Field(description="Modes with |lambda| <= radius were kept, rad/s.")
    full_n_states: int = Field(description="States of the full model.")
    kept_eigenvalues: list[list[float]] = Field(description="[real, imag] of the kept poles, 1/s.")
    modal_condition_number: float | None = Field(description="Condition number of the modal transform (modal methods).")
