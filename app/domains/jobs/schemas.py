"""Request and response bodies of ``/api/v1/jobs``.

``POST /jobs`` takes ``{"kind", "params"}``; ``kind`` selects the params schema (a
discriminated union), so a bad parameter is a 422 naming ``params.<field>``.
"""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from app.domains.analyses.stability_schemas import MillingChannel
from app.domains.responses import ResponseModel
from app.domains.validation import MAX_ID, JSONObject, Name

JOB_STATUSES = ("queued", "running", "done", "failed", "cancelled", "interrupted")
JobStatus = Literal["queued", "running", "done", "failed", "cancelled", "interrupted"]
JobKind = Literal["robust_bmax", "milling_chart", "sweep", "identify", "diagnose", "pd_optimum"]


class DistributionSpec(BaseModel):
    """One uncertain parameter: normal(mean, std), lognormal(mean, std of the quantity itself),
    uniform(low, high) or truncated_normal(mean, std, low, high)."""

    model_config = ConfigDict(extra="forbid")

    dist: Literal["normal", "lognormal", "uniform", "truncated_normal"] = Field(description="The distribution.")
    mean: float | None = Field(default=None, description="Mean (normal, lognormal, truncated_normal).")
    std: float | None = Field(default=None, ge=0, description="Standard deviation (normal, lognormal, "
                              "truncated_normal; of the untruncated normal for the latter).")
    low: float | None = Field(default=None, description="Lower bound (uniform, truncated_normal).")
    high: float | None = Field(default=None, description="Upper bound (uniform, truncated_normal).")

    @model_validator(mode="after")
    def _check(self) -> DistributionSpec:
        need = {"normal": ("mean", "std"), "lognormal": ("mean", "std"), "uniform": ("low", "high"),
                "truncated_normal": ("mean", "std", "low", "high")}[self.dist]
        for k in need:
            if getattr(self, k) is None:
                raise ValueError(f"a {self.dist} distribution needs {k}")
        for k in {"mean", "std", "low", "high"} - set(need):
            if getattr(self, k) is not None:
                raise ValueError(f"a {self.dist} distribution takes {list(need)}, not {k}")
        if self.low is not None and self.high is not None and not self.low <= self.high:
            raise ValueError("low must be <= high")
        if self.dist == "lognormal" and self.mean is not None and self.mean <= 0:
            raise ValueError("the mean of a lognormal must be > 0")
        if self.dist == "truncated_normal" and not (self.low <= self.mean <= self.high):  # type: ignore[operator]
            raise ValueError("the mean of a truncated normal must lie in [low, high]")
        return self


class _RigSubject(BaseModel):
    model_config = ConfigDict(extra="forbid")

    rig_id: int | None = Field(default=None, ge=1, le=MAX_ID, description="A stored rig (version) id.")
    preset: Name | None = Field(default=None, description="A shipped rig preset, e.g. 'seed-rig'.")
    output: Name = Field(default="y_t", description="Output of the b_max channel (a sensor).")
    input: Name = Field(default="w", description="Input of the b_max channel (an actuator input).")

    @model_validator(mode="after")
    def _one_rig(self) -> _RigSubject:
        if (self.rig_id is None) == (self.preset is None):
            raise ValueError("give exactly one of rig_id and preset")
        return self


class RobustBmaxParams(_RigSubject):
    """``kind: "robust_bmax"``: b_max of a rig under parameter uncertainty."""

    parameters: dict[Annotated[str, Field(min_length=1, max_length=200)], DistributionSpec] = Field(
        min_length=1, max_length=20,
        description="{JSON path in the rig: distribution}, e.g. {'materials.aluminium.E_Pa': {'dist': 'normal', "
                    "'mean': 7.17e10, 'std': 2e9}}.")
    samples: int = Field(default=1000, ge=2, le=100_000, description="Number of samples.")
    seed: int = Field(default=0, ge=0, le=2**32 - 1, description="Seed: sample i uses SeedSequence(seed, (0, i)).")
    sampling: Literal["random", "latin_hypercube"] = Field(default="random", description="Plain Monte Carlo or "
                                                           "Latin hypercube.")
    depth_limit: float | None = Field(default=None, gt=0, le=1e300,
                                      description="Give probability_below = P(b_max < depth_limit); in b_max's unit "
                                                  "(force per length, N/m for a rig).")


class MillingChartSetup(BaseModel):
    """The ``milling`` object of ``POST /models/{id}/stability`` (without ``measurement_id``)."""

    model_config = ConfigDict(extra="forbid")

    teeth: int = Field(ge=1, le=200, description="Number of teeth N.")
    K_t_N_per_mm2: float = Field(gt=1e-9, le=1e9, description="Tangential cutting coefficient K_t, N/mm^2.")
    K_r: float = Field(ge=0, le=10, description="Radial-to-tangential ratio K_n / K_t.")
    radial_immersion: float = Field(gt=0, le=1, description="a_e / D; 1 is slotting.")
    mode: Literal["up", "down"] = Field(default="down", description="Up (conventional) or down (climb) milling.")
    x_channel: MillingChannel | None = Field(default=None, description="Feed-direction channel (default y_t / w).")
    y_channel: MillingChannel | None = Field(default=None, description="Normal-direction channel; omitted: rigid.")


class MillingChartParams(BaseModel):
    """``kind: "milling_chart"``: depth limit per spindle speed by semi-discretisation."""

    model_config = ConfigDict(extra="forbid")

    model_id: int = Field(ge=1, le=MAX_ID, description="The stored model (displacement per force channels).")
    milling: MillingChartSetup = Field(description="Cutter and engagement.")
    spindle_speed_rpm: list[Annotated[float, Field(gt=0, le=1e7)]] = Field(
        min_length=2, max_length=2, description="[min, max] spindle speed, rev/min.")
    points: int = Field(default=100, ge=1, le=5000, description="Evenly spaced speeds.")
    depth_rtol: float = Field(default=0.005, ge=1e-4, le=0.2, description="Relative bracket width of each depth "
                              "limit.")
    steps: int | None = Field(default=None, ge=4, le=512, description="Steps per tooth period at every speed "
                              "(default chosen from the modes: 24 per period of the fastest mode, at least 40).")
    grid_depths: list[Annotated[float, Field(ge=0, le=1e6)]] | None = Field(
        default=None, min_length=1, max_length=400,
        description="Also return the spectral radius at these depths (model length unit) at every speed: "
                    "result.grid {depths, spectral_radius[speed][depth]}.")

    @model_validator(mode="after")
    def _range(self) -> MillingChartParams:
        if self.spindle_speed_rpm[1] < self.spindle_speed_rpm[0]:
            raise ValueError("spindle_speed_rpm must be [min, max] with min <= max")
        return self


class SweepAxis(BaseModel):
    model_config = ConfigDict(extra="forbid")

    path: Annotated[str, Field(min_length=1, max_length=200)] = Field(description="JSON path in the rig.")
    values: list[float] | None = Field(default=None, min_length=1, max_length=1000, description="The values.")
    min: float | None = Field(default=None, description="First value (with max and points).")
    max: float | None = Field(default=None, description="Last value.")
    points: int | None = Field(default=None, ge=1, le=1000, description="Evenly spaced values from min to max.")

    @model_validator(mode="after")
    def _given(self) -> SweepAxis:
        if self.values is None and (self.min is None or self.max is None or self.points is None):
            raise ValueError("give values, or min, max and points")
        if self.values is not None and (self.min is not None or self.max is not None or self.points is not None):
            raise ValueError("give values or min/max/points, not both")
        if self.min is not None and self.max is not None and self.max < self.min:
            raise ValueError("max must be >= min")
        return self

    def count(self) -> int:
        return len(self.values) if self.values is not None else int(self.points or 0)


class SweepParams(_RigSubject):
    """``kind: "sweep"``: b_max or the tool-mode damping over a grid of up to three rig parameters."""

    axes: list[SweepAxis] = Field(min_length=1, max_length=3, description="One to three parameter axes.")
    quantity: Literal["b_max", "tool_damping"] = Field(default="b_max", description="What to map.")

    @model_validator(mode="after")
    def _size(self) -> SweepParams:
        n = 1
        for ax in self.axes:
            n *= ax.count()
        if n > 100_000:
            raise ValueError(f"the grid has {n} points; at most 100000")
        return self


class RobustBmaxJob(BaseModel):
    model_config = ConfigDict(extra="forbid")
    kind: Literal["robust_bmax"]
    params: RobustBmaxParams


class MillingChartJob(BaseModel):
    model_config = ConfigDict(extra="forbid")
    kind: Literal["milling_chart"]
    params: MillingChartParams


class SweepJob(BaseModel):
    model_config = ConfigDict(extra="forbid")
    kind: Literal["sweep"]
    params: SweepParams


#: The params schema of each kind (validated by the service, so that errors name ``params.<field>``).
PARAMS_OF_KIND: dict[str, type[BaseModel]] = {
    "robust_bmax": RobustBmaxParams, "milling_chart": MillingChartParams, "sweep": SweepParams,
}


class JobCreate(BaseModel):
    """``{"kind", "params"}``; params as in RobustBmaxParams, MillingChartParams or SweepParams."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{"kind": "milling_chart", "params": {
        "model_id": 3, "milling": {"teeth": 2, "K_t_N_per_mm2": 600.0, "K_r": 0.3, "radial_immersion": 0.5},
        "spindle_speed_rpm": [3000.0, 9000.0], "points": 5}}]})

    kind: Literal["robust_bmax", "milling_chart", "sweep"] = Field(description="What to run.")
    params: JSONObject = Field(description="The kind's parameters: robust_bmax {rig_id | preset, parameters, "
                               "samples, seed, sampling, output, input, depth_limit}; milling_chart {model_id, "
                               "milling, spindle_speed_rpm, points, depth_rtol, steps}; sweep {rig_id | preset, "
                               "axes, quantity, output, input} (docs/jobs.md).")


class JobProgress(ResponseModel):
    done: int = Field(description="Items done (samples, speeds, grid points).")
    total: int = Field(description="Items in all.")
    fraction: float = Field(description="done / total.")
    stage: str = Field(description="queued, prepare, samples, speeds, grid, summary, done...")


class JobError(ResponseModel):
    error: str = Field(description="Error code.")
    detail: str = Field(description="What went wrong, in the user's terms.")
    field: str | None = Field(description="The request field at fault, or null.")


class JobCreated(ResponseModel):
    id: int = Field(description="Job id.")
    status_url: str = Field(description="Where to follow it (also the Location header).")
    status: JobStatus = Field(description="Status right after submission (done when an identical job's "
                              "result was stored).")


class JobRead(ResponseModel):
    """A job: its status, progress and (when done) result or (when failed) error."""

    OMIT_WHEN_UNSET = frozenset({"result", "error"})

    id: int = Field(description="Job id.")
    kind: str = Field(description="robust_bmax, milling_chart, sweep, identify, diagnose, pd_optimum.")
    status: JobStatus = Field(description="queued, running, done, failed, cancelled or interrupted.")
    progress: JobProgress = Field(description="How far it is.")
    result: dict[str, Any] | None = Field(default=None, description="The answer (status done).")
    error: JobError | None = Field(default=None, description="Why it failed or was interrupted.")
    params: dict[str, Any] = Field(description="The job's parameters as submitted.")
    analysis_id: int | None = Field(description="The stored analysis holding the result.")
    cancel_requested: bool = Field(description="A cancellation was asked for.")
    status_url: str = Field(description="This job's URL.")
    created_at: datetime = Field(description="Submitted.")
    started_at: datetime | None = Field(description="Started running.")
    finished_at: datetime | None = Field(description="Finished (done, failed, cancelled, interrupted).")


class JobSummary(ResponseModel):
    id: int = Field(description="Job id.")
    kind: str = Field(description="Job kind.")
    status: JobStatus = Field(description="Status.")
    progress: JobProgress = Field(description="How far it is.")
    status_url: str = Field(description="The job's URL.")
    created_at: datetime = Field(description="Submitted.")
    finished_at: datetime | None = Field(description="Finished.")


class JobList(ResponseModel):
    items: list[JobSummary] = Field(description="One page of jobs, newest first.")
    total: int = Field(description="Jobs matching the filter.")
    limit: int = Field(description="Page size.")
    offset: int = Field(description="Rows skipped.")
