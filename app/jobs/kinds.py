"""The job kinds that run on Dask: robust b_max, milling charts, sweeps.

Each kind is a small picklable *work* object: ``size`` items split into chunks,
``run_chunk(start, stop)`` (a pure function of the object and the range, run on a
worker) and ``finish(chunk_results)`` (on the caller). Building a work object validates
everything a user sends (errors name the request field, ``params.``-relative), so a bad
job is refused before anything is stored or submitted. Neither the service nor the CLI
knows more about a kind than :func:`robust_work`, :func:`milling_work` and :func:`sweep_work`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.engine.core.errors import InvalidParameterError
from app.engine.core.statespace import FloatArray, StateSpace
from app.engine.stability.bmax import cutting_coefficient_to_model_units, force_per_length_unit
from app.engine.stability.milling import MillingSetup
from app.engine.stability.robust import (
    Distribution,
    RigSampler,
    RobustProblem,
    SampleResult,
    SweepProblem,
    nominal_b_max,
    samples_table,
    summarise,
)
from app.engine.stability.semidiscretisation import (
    MillingPlant,
    depth_limits,
    milling_plant,
    monodromy_dimension,
    spectral_radius,
    speed_grid,
    steps_for,
    zero_order_start,
)
from app.engine.structure.rig import SI_UNITS, RigDescription

#: Largest monodromy matrix a milling chart forms (its eigenvalues cost O(dim^3) per speed and depth).
MAX_MONODROMY_DIM = 1200
#: The kinds built here (the service adds the wrappers of existing endpoints).
KINDS = ("robust_bmax", "milling_chart", "sweep")


@dataclass(frozen=True)
class RobustWork:
    """``kind: "robust_bmax"``: samples in chunks, then the summary."""

    problem: RobustProblem
    chunk: int = 20
    stage: str = "samples"

    @property
    def size(self) -> int:
        return self.problem.samples

    def run_chunk(self, start: int, stop: int) -> list[SampleResult]:
        return self.problem.run_chunk(start, stop)

    def prepare(self) -> dict[str, Any]:
        nominal = nominal_b_max(self.problem.sampler)
        if nominal.status != "ok":
            raise InvalidParameterError(f"the nominal rig has no b_max: {nominal.reason or nominal.status}",
                                        field="rig")
        return {"nominal": nominal.b_max}

    def finish(self, chunks: Sequence[list[SampleResult]], prepared: Mapping[str, Any]) -> dict[str, Any]:
        results = [r for c in chunks for r in c]
        out = summarise(self.problem, results, prepared["nominal"], force_per_length_unit(SI_UNITS))
        out["samples_table"] = samples_table(self.problem, results)
        return out


@dataclass(frozen=True)
class MillingWork:
    """``kind: "milling_chart"``: speeds in chunks (each chunk vectorised)."""

    plant: MillingPlant
    setup: MillingSetup
    speeds: FloatArray
    start: FloatArray
    depth_rtol: float
    asymptote: float | None
    steps: int | None = None
    grid_depths: FloatArray | None = None
    chunk: int = 25
    stage: str = "speeds"

    @property
    def size(self) -> int:
        return int(self.speeds.size)

    def run_chunk(self, start: int, stop: int) -> dict[str, Any]:
        from app.engine.core.threads import blas_threads

        with blas_threads():
            lim = depth_limits(self.plant, self.setup, self.speeds[start:stop], self.depth_rtol,
                               self.start[start:stop], self.steps)
            rho = None if self.grid_depths is None else spectral_radius(
                self.plant, self.setup, self.speeds[start:stop], self.grid_depths, self.steps)
        return {"depth": lim.depth_limit, "boundary": list(lim.boundary), "steps": lim.steps_per_period,
                "mu": lim.critical_multiplier, "rho": rho}

    def prepare(self) -> dict[str, Any]:
        return {}

    def finish(self, chunks: Sequence[dict[str, Any]], prepared: Mapping[str, Any]) -> dict[str, Any]:
        depth = np.concatenate([c["depth"] for c in chunks])
        mu = np.concatenate([c["mu"] for c in chunks])
        out: dict[str, Any] = {
            "spindle_speed_rpm": self.speeds.tolist(),
            "depth_limit": depth.tolist(),
            "depth_unit": self.plant.length_unit,
            "boundary": [b for c in chunks for b in c["boundary"]],
            "steps_per_period": [int(m) for c in chunks for m in c["steps"]],
            "method": "semi-discretisation",
            "depth_rtol": self.depth_rtol,
            "critical_multiplier": {"real": mu.real.tolist(), "imag": mu.imag.tolist()},
            "zero_order_asymptote": self.asymptote,
        }
        if self.grid_depths is not None:
            out["grid"] = {"depths": self.grid_depths.tolist(),
                           "spectral_radius": np.vstack([c["rho"] for c in chunks]).tolist()}
        return out


@dataclass(frozen=True)
class SweepWork:
    """``kind: "sweep"``: grid points in chunks, the answer as nested arrays."""

    problem: SweepProblem
    chunk: int = 20
    stage: str = "grid"

    @property
    def size(self) -> int:
        return self.problem.size

    def run_chunk(self, start: int, stop: int) -> list[SampleResult]:
        return self.problem.run_chunk(start, stop)

    def prepare(self) -> dict[str, Any]:
        return {}

    def finish(self, chunks: Sequence[list[SampleResult]], prepared: Mapping[str, Any]) -> dict[str, Any]:
        return self.problem.summarise([r for c in chunks for r in c], force_per_length_unit(SI_UNITS))


Work = RobustWork | MillingWork | SweepWork


def run_chunk(work: Work, start: int, stop: int) -> Any:
    """The Dask task: one chunk of ``work`` (module-level so workers can import it)."""
    return work.run_chunk(start, stop)


# --------------------------------------------------------------------------- building


def _channel(value: Any, field: str) -> tuple[str, str] | None:
    if value is None:
        return None
    if isinstance(value, Mapping):
        out, inp = value.get("output"), value.get("input")
    elif isinstance(value, Sequence) and not isinstance(value, str) and len(value) == 2:
        out, inp = value[0], value[1]
    else:
        raise InvalidParameterError(f"{field} must be {{'output', 'input'}}", field=field)
    if not isinstance(out, str) or not isinstance(inp, str):
        raise InvalidParameterError(f"{field} must name an output and an input", field=field)
    return out, inp


def robust_work(desc: RigDescription, params: Mapping[str, Any]) -> RobustWork:
    """Validate a ``robust_bmax`` job's params (rig already resolved) into work."""
    dists = params.get("parameters") or {}
    if not isinstance(dists, Mapping) or not dists:
        raise InvalidParameterError("parameters needs at least one {path: distribution}", field="params.parameters")
    paths = tuple(str(p) for p in dists)
    try:
        sampler = RigSampler(desc, paths, str(params.get("output", "y_t")), str(params.get("input", "w")))
    except InvalidParameterError as exc:
        f = exc.field
        raise InvalidParameterError(str(exc), field=f"params.parameters.{f}" if f in paths else f"params.{f}") \
            from None
    dlist = tuple(Distribution.from_dict(dists[p], f"params.parameters.{p}") for p in paths)
    depth_limit = params.get("depth_limit")
    problem = RobustProblem(sampler, dlist, int(params.get("samples", 1000)), int(params.get("seed", 0)),
                            str(params.get("sampling", "random")),
                            None if depth_limit is None else float(depth_limit))
    return RobustWork(problem)


def milling_work(sys: StateSpace, params: Mapping[str, Any]) -> MillingWork:
    """Validate a ``milling_chart`` job's params (model already resolved) into work."""
    m = params.get("milling")
    if not isinstance(m, Mapping):
        raise InvalidParameterError("milling is required", field="params.milling")
    kt = cutting_coefficient_to_model_units(float(m["K_t_N_per_mm2"]), sys.units)
    setup = MillingSetup(int(m["teeth"]), kt, float(m["K_r"]), float(m["radial_immersion"]), m.get("mode", "down"))
    x = _channel(m.get("x_channel"), "params.milling.x_channel") or ("y_t", "w")
    y = _channel(m.get("y_channel"), "params.milling.y_channel")
    for ch, fld in ((x, "x_channel"), (y, "y_channel")):
        if ch is None:
            continue
        if ch[0] not in sys.outputs:
            raise InvalidParameterError(f"output {ch[0]!r} is not in the model {list(sys.outputs)}",
                                        field=f"params.milling.{fld}.output")
        if ch[1] not in sys.inputs:
            raise InvalidParameterError(f"input {ch[1]!r} is not in the model {list(sys.inputs)}",
                                        field=f"params.milling.{fld}.input")
    rng = params.get("spindle_speed_rpm")
    if not isinstance(rng, Sequence) or len(rng) != 2:
        raise InvalidParameterError("spindle_speed_rpm must be [min, max]", field="params.spindle_speed_rpm")
    speeds = speed_grid((float(rng[0]), float(rng[1])), int(params.get("points", 100)))
    rtol = float(params.get("depth_rtol", 0.005))
    if not 1e-4 <= rtol <= 0.2:
        raise InvalidParameterError("depth_rtol must be in [1e-4, 0.2]", field="params.depth_rtol")
    plant = milling_plant(sys, x, y)
    steps = params.get("steps")
    tau = 60.0 / (setup.teeth * speeds)
    m_max = int(steps) if steps is not None else int(np.max(steps_for(plant, tau)))
    dim = monodromy_dimension(plant, setup, m_max)
    if dim > MAX_MONODROMY_DIM:
        raise InvalidParameterError(
            f"the monodromy matrix would have {dim} rows ({plant.n} states and the delayed outputs of "
            f"{m_max} steps per period); "
            f"at most {MAX_MONODROMY_DIM}: reduce the model to its modes in the cutting band "
            "(POST /api/v1/models/{id}/reduce), raise the lowest speed or give fewer steps", field="params.model_id")
    start, asym = zero_order_start(sys, setup, x, y, speeds)
    if start is None:
        start = np.ones(speeds.size)
    grid = params.get("grid_depths")
    if grid is not None:
        grid = np.asarray(grid, dtype=float)
        if grid.ndim != 1 or grid.size < 1 or np.any(~np.isfinite(grid)) or np.any(grid < 0):
            raise InvalidParameterError("grid_depths must be a list of depths >= 0", field="params.grid_depths")
    return MillingWork(plant, setup, speeds, np.asarray(start, float), rtol, asym,
                       None if steps is None else int(steps), grid)


def sweep_work(desc: RigDescription, params: Mapping[str, Any]) -> SweepWork:
    """Validate a ``sweep`` job's params: ``axes`` of ``{"path", "values"}`` or
    ``{"path", "min", "max", "points"}``, ``quantity`` b_max or tool_damping."""
    axes_raw = params.get("axes")
    if not isinstance(axes_raw, Sequence) or not 1 <= len(axes_raw) <= 3:
        raise InvalidParameterError("axes must list one to three parameters", field="params.axes")
    paths: list[str] = []
    axes: list[tuple[float, ...]] = []
    for k, ax in enumerate(axes_raw):
        f = f"params.axes[{k}]"
        if not isinstance(ax, Mapping) or not isinstance(ax.get("path"), str):
            raise InvalidParameterError(f"{f} needs a path", field=f"{f}.path")
        if ax.get("values") is not None:
            vals = tuple(float(v) for v in ax["values"])
        else:
            lo, hi, n = ax.get("min"), ax.get("max"), ax.get("points")
            if lo is None or hi is None or n is None:
                raise InvalidParameterError(f"{f} needs values or min, max and points", field=f"{f}.values")
            if not (math.isfinite(float(lo)) and math.isfinite(float(hi))) or float(hi) < float(lo):
                raise InvalidParameterError(f"{f}: min must be <= max", field=f"{f}.max")
            vals = tuple(float(v) for v in np.linspace(float(lo), float(hi), int(n)))
        if not vals:
            raise InvalidParameterError(f"{f} has no values", field=f"{f}.values")
        paths.append(ax["path"])
        axes.append(vals)
    if len(set(paths)) != len(paths):
        raise InvalidParameterError("each axis needs its own parameter", field="params.axes")
    try:
        sampler = RigSampler(desc, tuple(paths), str(params.get("output", "y_t")), str(params.get("input", "w")))
    except InvalidParameterError as exc:
        if exc.field in paths:
            raise InvalidParameterError(str(exc), field=f"params.axes[{paths.index(exc.field)}].path") from None
        raise InvalidParameterError(str(exc), field=f"params.{exc.field}") from None
    return SweepWork(SweepProblem(sampler, tuple(axes), str(params.get("quantity", "b_max"))))


__all__ = ["KINDS", "MillingWork", "RobustWork", "SweepWork", "Work", "milling_work", "robust_work", "run_chunk",
           "sweep_work"]
