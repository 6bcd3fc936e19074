"""Bodies of ``/api/v1/measurements``."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from pydantic import BaseModel, ConfigDict, Field

from app.domains.responses import ResponseModel
from app.domains.validation import MAX_ID, JSONObject, Name, Text


class ChannelIn(BaseModel):
    """One (output, input) channel: ``real``/``imag`` or ``magnitude``/``phase_deg``."""

    model_config = ConfigDict(extra="forbid")

    output: Name
    input: Name
    real: list[float] | None = None
    imag: list[float] | None = None
    magnitude: list[float] | None = None
    phase_deg: list[float] | None = None
    std: list[float] | None = Field(default=None, description="Standard deviation of the complex estimate.")
    coherence: list[float] | None = Field(default=None, description="In [0, 1].")


class LevelIn(BaseModel):
    model_config = ConfigDict(extra="forbid")

    excitation_level: float
    omega_rad_s: list[float]
    channels: list[ChannelIn]


class MeasurementCreate(BaseModel):
    """JSON body: one grid with ``omega_rad_s`` and ``channels``, or several ``levels``."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{
        "name": "example-frf", "omega_rad_s": [100.0, 500.0, 1000.0], "channels": [
            {"output": "y_t", "input": "w", "real": [1e-6, -2e-6, -1e-7], "imag": [-1e-7, -3e-6, -1e-8]}]}]})

    name: Name
    omega_rad_s: list[float] | None = Field(default=None, description="Strictly increasing, > 0, rad/s.")
    channels: list[ChannelIn] | None = None
    excitation_level: float | None = None
    levels: list[LevelIn] | None = Field(default=None, description="One grid per excitation level.")
    units: dict[str, str] | None = None
    description: Text = Field(default="", max_length=20_000)
    rig_id: int | None = Field(default=None, ge=1, le=MAX_ID, description="The rig it was measured on.")
    meta: JSONObject = Field(default_factory=dict)


class MeasurementSummary(ResponseModel):
    """A stored measurement without its data."""

    id: int = Field(description="Measurement id.")
    name: str
    outputs: list[str] = Field(description="Measured outputs.")
    inputs: list[str] = Field(description="Excited inputs.")
    points: int = Field(description="Frequency points of the (first) grid.")
    omega_min_rad_s: float = Field(description="Lowest frequency, rad/s.")
    omega_max_rad_s: float = Field(description="Highest frequency, rad/s.")
    n_levels: int = Field(description="Number of excitation levels (grids).")
    excitation_levels: list[float | None] = Field(description="The level of each grid (null: not given).")
    units: dict[str, str] = Field(description='{"length", "force", "time"} of the data (SI when not given).')
    description: str
    rig_id: int | None = Field(description="The rig it was measured on.")
    created_at: datetime


class ChannelOut(ResponseModel):
    """One measured (output, input) channel, in the measurement's units."""

    output: str
    input: str
    real: list[float] = Field(description="Re G at each frequency.")
    imag: list[float] = Field(description="Im G at each frequency.")
    magnitude: list[float] = Field(description="|G| at each frequency.")
    phase_deg: list[float] = Field(description="Phase, degrees.")
    std: list[float] | None = Field(default=None, description="Standard deviation of the complex estimate "
                                    "(null when not measured).")
    coherence: list[float] | None = Field(default=None, description="In [0, 1] (null when not measured).")


class LevelOut(ResponseModel):
    """The data of one excitation level."""

    excitation_level: float | None
    omega_rad_s: list[float] = Field(description="Strictly increasing, rad/s.")
    channels: list[ChannelOut]


class MeasurementDetail(MeasurementSummary):
    """The data in the frequency-response channel shape (the first level at the top;
    every level in ``levels`` when there are several)."""

    omega_rad_s: list[float] = Field(description="The first level's grid, rad/s.")
    channels: list[ChannelOut]
    levels: list[LevelOut] | None = Field(default=None, description="Every level (null with a single one).")
    meta: dict[str, Any] = Field(description="Free JSON metadata.")


class MeasurementList(ResponseModel):
    """One page of measurements, oldest first."""

    items: list[MeasurementSummary]
    total: int = Field(description="Number of measurements matching the filters (all pages).")
    limit: int = Field(description="Page size.")
    offset: int = Field(description="Measurements skipped.")
