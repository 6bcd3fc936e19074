"""Request and response bodies of ``/api/v1/models``."""

from __future__ import annotations

from datetime import datetime
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from app.domains.responses import NamedModeRead, ResponseModel
from app.domains.size_limits import check_state_dimensions
from app.domains.validation import JSONObject, Name, Text

Matrix = list[list[float]]

def non_empty_matrix(schema: dict[str, Any]) -> None:
    """At least one row of at least one entry, in the OpenAPI document (the engine refuses an empty A,
    B or C naming it; the shapes' agreement, n x n, n x m, p x n, is beyond JSON Schema and said in
    the descriptions)."""
    schema["minItems"] = 1
    schema["items"]["minItems"] = 1

UNITS_DOC = 'Units of the numbers: {"length": "m"|"mm"|"um", "force": "N"|"kN", "time": "s"}; missing keys are SI.'


class ModelCreate(BaseModel):
    """The model POST body (also the MODEL.json file of the CLI)."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{
        "name": "example-tool-mode", "A": [[0.0, 1.0], [-298116.0, -15.8]], "B": [[0.0], [1.0]], "C": [[1.0, 0.0]],
        "inputs": ["w"], "outputs": ["y_t"], "units": {"length": "mm", "force": "N", "time": "s"}}]})

    name: Name = Field(description="Unique name.")
    A: Matrix = Field(description="n x n state matrix, list of rows.", json_schema_extra=non_empty_matrix)
    B: Matrix = Field(description="n x m input matrix.", json_schema_extra=non_empty_matrix)
    C: Matrix = Field(description="p x n output matrix.", json_schema_extra=non_empty_matrix)
    D: Matrix | None = Field(default=None, description="p x m feedthrough; zeros when omitted.")
    inputs: list[Name] | None = Field(default=None, description="m input names (u1.. when omitted).")
    outputs: list[Name] | None = Field(default=None, description="p output names (y1.. when omitted).")
    states: list[Name] | None = Field(default=None, description="n state names (optional).")
    units: dict[str, str] | None = Field(default=None, description=UNITS_DOC)
    description: Text = Field(default="", max_length=20_000)
    meta: JSONObject = Field(default_factory=dict, description="Free JSON metadata.")

    @model_validator(mode="before")
    @classmethod
    def _size_first(cls, data: Any) -> Any:
        """413 on the decoded lengths (rows of A and B, columns of A and C) before any float is built."""
        check_state_dimensions(data, rows=("A", "B"), columns=("A", "C"))
        return data

    @model_validator(mode="after")
    def _strip_name(self) -> ModelCreate:
        self.name = self.name.strip()
        if not self.name:
            raise ValueError("name must not be blank")
        return self


class ModelSummary(ResponseModel):
    """A stored model without its matrices."""

    id: int = Field(description="Model id.")
    name: str
    n_states: int
    n_inputs: int
    n_outputs: int
    inputs: list[str] = Field(description="Input names, in column order of B and D.")
    outputs: list[str] = Field(description="Output names, in row order of C and D.")
    states: list[str] | None = Field(description="State names (null when not given).")
    units: dict[str, str] = Field(description=UNITS_DOC)
    source: str = Field(description="user, seed, fe, reduced, identified, augmented, ...")
    parent_id: int | None = Field(description="The model it was derived from.")
    rig_id: int | None = Field(description="The rig version it was built from or belongs to.")
    measurement_id: int | None = Field(description="The measurement it was identified or diagnosed from.")
    description: str
    created_at: datetime


class ModelDetail(ModelSummary):
    """A stored model with its matrices (bit-exact float64 round trip), in the model's units."""

    A: Matrix = Field(description="n x n state matrix, list of rows.")
    B: Matrix = Field(description="n x m input matrix.")
    C: Matrix = Field(description="p x n output matrix.")
    D: Matrix = Field(description="p x m feedthrough.")
    meta: dict[str, Any] = Field(description="Free JSON metadata (provenance details of derived models).")


class ModelList(ResponseModel):
    """One page of models, oldest first."""

    items: list[ModelSummary]
    total: int = Field(description="Number of models matching the filters (all pages).")
    limit: int = Field(description="Page size.")
    offset: int = Field(description="Models skipped.")


class Pole(ResponseModel):
    """A pole with its natural frequency and damping."""

    real: float = Field(description="Real part, 1/s.")
    imag: float = Field(description="Imaginary part, rad/s.")
    omega_n_rad_s: float = Field(description="Natural frequency |p|, rad/s.")
    zeta: float = Field(description="Damping ratio -Re(p)/|p|.")
    mode: str | None = Field(default=None, description='Name of the mode the pole belongs to ("tool", "pitching", '
                             '"mode_<k>"; null for a real pole or an undecided one; docs/modes.md).')
    identity: Literal["named", "ambiguous", "controller_state"] | None = Field(
        default=None, description="How sure the name is (null for a real pole).")


class PolesRead(ResponseModel):
    """Every pole of a model, and the names of its oscillating modes."""

    model_id: int
    n_states: int
    stable: bool = Field(description="Every pole has a negative real part.")
    poles: list[Pole] = Field(description="Sorted by natural frequency.")
    modes: list[NamedModeRead] = Field(default_factory=list, description="The oscillating modes by natural frequency, "
                                       "each with its name, rule, confidence and reason.")
    mode_rules: dict[str, str] = Field(default_factory=dict, description="Each naming rule in words.")


class FrequencyResponseRequest(BaseModel):
    """Either an explicit ``omega_rad_s`` list or a grid (``omega_min``, ``omega_max``, ``points``)."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [
        {"omega_min": 100.0, "omega_max": 5000.0, "points": 50}]})

    omega_rad_s: list[float] | None = Field(default=None, description="Frequencies, rad/s (>= 0).")
    omega_min: float | None = Field(default=None, description="Grid start, rad/s.")
    omega_max: float | None = Field(default=None, description="Grid end, rad/s.")
    points: int | None = Field(default=None, description="Grid points.")
    spacing: Literal["log", "linear"] = "log"
    outputs: list[Text] | None = Field(default=None, description="Output names to keep (all when omitted).")
    inputs: list[Text] | None = Field(default=None, description="Input names to keep (all when omitted).")


class FrequencyResponseChannel(ResponseModel):
    """G(j omega) of one (output, input) channel, in the model's units (output unit per input unit)."""

    output: str
    input: str
    real: list[float] = Field(description="Re G at each frequency.")
    imag: list[float] = Field(description="Im G at each frequency.")
    magnitude: list[float] = Field(description="|G| at each frequency.")
    phase_deg: list[float] = Field(description="Phase in degrees, wrapped to (-180, 180].")


class FrequencyResponseRead(ResponseModel):
    """The frequency response of a model on the requested grid."""

    model_id: int
    omega_rad_s: list[float] = Field(description="The frequencies, rad/s.")
    method: str = Field(description="'modal' or 'schur': the decomposition used.")
    channels: list[FrequencyResponseChannel]


class Link(ResponseModel):
    """A provenance link to another stored object."""

    kind: str = Field(description="model, rig, measurement, controller or analysis")
    id: int
    relation: str = Field(description="e.g. derived_from, reduced_from, identified_from, calibrated_from")


class ProvenanceRead(ResponseModel):
    """Where a model came from and what was derived from it."""

    model_id: int
    parents: list[Link] = Field(description="What this model was derived from.")
    children: list[Link] = Field(description="What was derived from this model.")
