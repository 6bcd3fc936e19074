"""Identify a model from a stored measurement and store it; compare stored models with one.

No SQL here: measurements and models are read and written through their domains'
services (``load_frequency_data``, ``store_model``).
"""

from __future__ import annotations

from sqlalchemy.orm import Session

from app.config import Settings
from app.db.session import release_connection
from app.domains import budget
from app.domains.errors import InvalidRequestError
from app.domains.identification.schemas import (
    CompareRead,
    CompareRequest,
    IdentifyRead,
    IdentifyRequest,
)
from app.domains.kit import isolate
from app.domains.measurements.service import get_row as get_measurement_row
from app.domains.measurements.service import to_frequency_data
from app.domains.models.service import detail, get_row, store_model, to_state_space
from app.engine.core import cost
from app.engine.core.fdata import FrequencyData
from app.engine.core.jsonable import plain
from app.engine.identification.compare import compare as engine_compare
from app.engine.identification.identify import DEFAULT_MAX_ORDER, pick_level
from app.engine.identification.identify import identify as engine_identify

#: Highest order ``"auto"`` tries when the request does not say (the engine's default, as the CLI's).
DEFAULT_AUTO_MAX_ORDER = DEFAULT_MAX_ORDER


def check_budget(settings: Settings | None, fd: FrequencyData, body: IdentifyRequest, max_order: int) -> None:
    """413 when the fit is estimated over the request budgets: naming the order, or the measurement
    when even order 1 is (:func:`app.engine.core.cost.identify`)."""
    k = (len(body.outputs) if body.outputs else len(fd.outputs)) * (len(body.inputs) if body.inputs else len(fd.inputs))
    auto = body.order == "auto"
    order = max_order if auto else int(body.order)
    budget.check_cost(settings, cost.identify(order, fd.points, k, auto), "max_order" if auto else "order",
                      budget.SMALLER, floor=(cost.identify(1, fd.points, k), "measurement_id"))


def identify(session: Session, measurement_id: int, body: IdentifyRequest, settings: Settings) -> IdentifyRead:
    """Fit a model to measurement ``measurement_id`` and store it (source ``identified``)."""
    row = get_measurement_row(session, measurement_id)
    fd = pick_level(to_frequency_data(row), body.excitation_level)
    limit = settings.MAX_IDENTIFY_ORDER
    if body.order == "auto":
        max_order = body.max_order if body.max_order is not None else min(DEFAULT_AUTO_MAX_ORDER, limit)
        if max_order > limit:
            raise InvalidRequestError(
                f"max_order {max_order} is above this server's limit of {limit} (HILSTAB_MAX_IDENTIFY_ORDER)",
                field="max_order",
            )
    else:
        if body.max_order is not None:
            raise InvalidRequestError("max_order applies only to order 'auto'", field="max_order")
        max_order = limit
    check_budget(settings, fd, body, max_order)
    release_connection(session)  # the measurement is loaded: no pooled connection held while fitting
    result = isolate.run(lambda: engine_identify(
        fd, body.order, outputs=body.outputs, inputs=body.inputs, omega_min_rad_s=body.omega_min_rad_s,
        omega_max_rad_s=body.omega_max_rad_s, weighting=body.weighting, state_form=body.state_form,
        velocity_outputs=body.velocity_outputs, relative_degree=body.relative_degree, max_order=max_order,
        criterion=body.criterion, n_averages=body.n_averages,
    ), what="the identification", field="order")  # a worker process: stopped on cancel, memory-limited
    fit = plain(result.fit_dict(), "fit")
    name = body.name or f"{row.name} identified order {result.order}"
    band = result.band_rad_s
    stored = store_model(
        session, result.model, name, source="identified", measurement_id=row.id, rig_id=row.rig_id,
        make_unique=body.name is None,
        description=(
            f"{result.order}-state model identified from measurement {row.id} ({row.name}) over "
            f"{band[0]:g}-{band[1]:g} rad/s: NRMSE {result.fit.nrmse:.3g} against a noise level of "
            f"{result.noise.level:.3g}, weighting {result.weighting}, {result.state_form} form"
            f"{'; ' + str(len(result.warnings)) + ' warning(s)' if result.warnings else ''}."
        ),
        meta={"identification": {"request": body.model_dump(mode="json"), "fit": fit}},
    )
    return IdentifyRead(model_id=stored.id, model=detail(stored), fit=fit)


def compare(session: Session, measurement_id: int, body: CompareRequest) -> CompareRead:
    """The fit figures of stored models on measurement ``measurement_id``, and Bode overlay data."""
    row = get_measurement_row(session, measurement_id)
    fd = pick_level(to_frequency_data(row), body.excitation_level)
    model_rows = [get_row(session, mid) for mid in body.model_ids]
    models = [to_state_space(r) for r in model_rows]
    counts: list[int | None] = []
    for r in model_rows:
        ident = (r.meta or {}).get("identification", {})
        n = ident.get("fit", {}).get("n_params") if isinstance(ident, dict) else None
        counts.append(int(n) if isinstance(n, int) else None)
    names = [r.name for r in model_rows]
    release_connection(session)  # inputs loaded: no pooled connection held while comparing
    res = isolate.run(lambda: engine_compare(
        fd, models, names=names, outputs=body.outputs, inputs=body.inputs, omega_min_rad_s=body.omega_min_rad_s,
        omega_max_rad_s=body.omega_max_rad_s, n_params=counts,
    ), what="the comparison", field="model_ids")
    out = plain(res.to_dict())
    for entry, r in zip(out["models"], model_rows, strict=True):
        entry["model_id"] = r.id
    return CompareRead(measurement_id=row.id, **out)
