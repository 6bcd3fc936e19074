"""Bodies of the export and discretisation endpoints."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

from app.domains.responses import ResponseModel
from app.domains.validation import MAX_ID

ModelExportFormat = Literal["mat", "python-control", "json"]
MeasurementExportFormat = Literal["uff58", "csv", "csv-wide"]


class DiscretizeRequest(BaseModel):
    """How to sample a stored controller for the real-time target."""

    model_config = ConfigDict(extra="forbid")

    # 1 ns at the least: a denormal T (5e-324) made the Nyquist frequency pi/T infinite (issue 15, schemathesis)
    sample_time_s: float = Field(ge=1e-9, le=10.0, description="Sample time T of the target, s.")
    method: Literal["tustin", "zoh", "prewarp"] = Field(
        default="tustin", description="tustin (bilinear), zoh (zero-order hold) or prewarp (Tustin exact at "
        "prewarp_rad_s).")
    prewarp_rad_s: float | None = Field(default=None, gt=0, description="Prewarp frequency of the prewarp method, rad/s.")
    model_id: int | None = Field(
        default=None, ge=1, le=MAX_ID,
        description="Plant of the sampled loop (default: the model the controller was designed for).")
    cutting_output: str = Field(default="y_t", max_length=200, description="Tool output of the cutting channel.")
    cutting_input: str = Field(default="w", max_length=200, description="Cutting-force input of the cutting channel.")
    delay_samples: Literal[0, 1] = Field(
        default=1, description="Samples between reading y and applying u (1: the target's computation delay).")
    prefix: str = Field(default="hilstab_ctrl", pattern=r"^[A-Za-z_][A-Za-z0-9_]{0,30}$",
                        description="C identifier prefix of the generated code and its file names.")
    format: Literal["json", "mat"] = Field(
        default="json", description="json: this report; mat: the discrete matrices as a MATLAB file.")


class DiscretePole(ResponseModel):
    """A z-plane pole with its s-plane equivalent ln(z)/T."""

    real: float
    imag: float
    abs: float = Field(description="|z|; stable below 1.")
    omega_n_rad_s: float | None = Field(description="|ln z| / T, rad/s (null for z = 0).")
    zeta: float | None = Field(description="Damping ratio of ln(z)/T.")


class DiscreteMatrices(ResponseModel):
    """u[k] = C x[k] + D y[k]; x[k+1] = A x[k] + B y[k]."""

    A: list[list[float]]
    B: list[list[float]]
    C: list[list[float]]
    D: list[list[float]]
    sample_time_s: float
    method: str
    prewarp_rad_s: float | None
    inputs: list[str] = Field(description="Measurements y the controller reads.")
    outputs: list[str] = Field(description="Controls u it commands.")


class SampledLoopRead(ResponseModel):
    """The discrete controller around the zero-order-hold sampled plant."""

    model_id: int
    delay_samples: int
    stable: bool
    spectral_radius: float = Field(description="Largest |z| of the sampled loop.")
    poles: list[DiscretePole]
    output: str
    input: str
    b_max: float | None = Field(description="-1/(2 min Re G_d(e^{j omega T})), force per length (null: unstable or "
                                "no limit; see note).")
    b_max_unit: str
    chatter_frequency_rad_s: float | None
    nyquist_rad_s: float
    b_max_continuous: float | None = Field(description="b_max of the continuous loop, for comparison.")
    b_max_relative_change: float | None = Field(description="b_max / b_max_continuous - 1.")
    note: str | None


class CCodeRead(ResponseModel):
    """The generated C99 pair."""

    prefix: str
    header_name: str
    header: str
    source_name: str
    source: str


class DiscretizeRead(ResponseModel):
    """A discretised controller: matrices, poles, the sampled loop and its C code."""

    controller_id: int
    sample_time_s: float
    method: str
    prewarp_rad_s: float | None
    controller: DiscreteMatrices
    poles: list[DiscretePole]
    controller_stable: bool = Field(description="Every controller pole inside the unit circle.")
    closed_loop: SampledLoopRead | None = Field(description="null when neither the request nor the controller names "
                                                "a model.")
    code: CCodeRead
