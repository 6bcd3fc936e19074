"""The published reference models, offered by a fresh database (``hilstab seed``).

Source: ``app/data/published_models.json``, a copy of the project's shared reference
(chapter 5, eq. 5.14 and eq. 5.20; both with C = I and states [y_a, y_t, dy_a/dt, dy_t/dt]).

Decision on the B labels of eq. 5.14 (see docs/models.md): ``eq-5.14-fe-reduced`` uses
them SWAPPED relative to the print, B_w = [0, 0, 1.55, 54.5] (the large entry on the
tool-tip row) and B_u = [0, 0, 24.1, 5.26], because w, the emulated cutting force, acts
at the tool tip as in eq. 5.20, and because then -1 / (2 min Re g_yt,w) = 184.6, close to
eq. 5.20's 185.4 and the published b_K,max of 180, whereas the printed labels give 259.3.
``eq-5.14-as-printed`` keeps the print for audit. Units: the text implies mm and N; the
absolute units are uncertain (shared reference README), ratios and frequencies are firm.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from importlib import resources
from typing import Any

import numpy as np
from sqlalchemy.orm import Session

from app.domains.models.repository import MODELS
from app.domains.models.service import store_model
from app.engine.core.statespace import StateSpace

INPUTS = ["u", "w"]
OUTPUTS = ["y_a", "y_t", "dy_a", "dy_t"]
UNITS = {"length": "mm", "force": "N", "time": "s"}
UNITS_NOTE = (
    " Units: the text implies mm and N (b values in N/mm); the matrices' absolute units are not printed and are "
    "uncertain (a mass estimate from Table 5.1 does not fit mm and N), so treat absolute b values as "
    "unit-uncertain; natural frequencies and ratios are firm."
)


@dataclass(frozen=True)
class SeedModel:
    name: str
    description: str
    sys: StateSpace
    meta: dict[str, Any]


def _load_reference() -> dict[str, Any]:
    text = resources.files("app.data").joinpath("published_models.json").read_text(encoding="utf-8")
    data: dict[str, Any] = json.loads(text)
    return data


def _model(A: Any, b_u: list[float], b_w: list[float]) -> StateSpace:
    B = np.column_stack([np.asarray(b_u, dtype=float), np.asarray(b_w, dtype=float)])
    return StateSpace.from_arrays(A, B, np.eye(4), None, INPUTS, OUTPUTS, UNITS, OUTPUTS)


def reference_models() -> list[SeedModel]:
    """The three seed models, built from the shipped reference file."""
    ref = _load_reference()
    e14, e20 = ref["eq_5_14_fe_reduced"], ref["eq_5_20_identified"]
    return [
        SeedModel(
            "eq-5.14-fe-reduced",
            "4-state reduction of the FE model under PD control (eq. 5.13/5.14), C = I, states "
            "[y_a, y_t, dy_a/dt, dy_t/dt]. B_u and B_w are SWAPPED relative to the print: B_w = [0, 0, 1.55, 54.5] "
            "(w, the cutting force, acts at the tool tip as in eq. 5.20) and B_u = [0, 0, 24.1, 5.26]; with this "
            "labelling -1/(2 min Re g_yt,w) = 184.6, close to eq. 5.20 (185.4) and the published 180, the printed "
            "labels give 259.3." + UNITS_NOTE,
            _model(e14["A"], e14["B_w_as_printed"], e14["B_u_as_printed"]),
            {"reference": "eq. 5.14", "b_labels": "swapped relative to the print"},
        ),
        SeedModel(
            "eq-5.14-as-printed",
            "eq. 5.14 exactly as printed, kept for audit: B_u = [0, 0, 1.55, 54.5], B_w = [0, 0, 24.1, 5.26] "
            "(see eq-5.14-fe-reduced for the labelling hilstab uses)." + UNITS_NOTE,
            _model(e14["A"], e14["B_u_as_printed"], e14["B_w_as_printed"]),
            {"reference": "eq. 5.14", "b_labels": "as printed"},
        ),
        SeedModel(
            "eq-5.20-identified",
            "4-state model identified from measured frequency responses, transformed so that the states are the "
            "measured outputs (eq. 5.19/5.20), C = I, B_u and B_w as printed." + UNITS_NOTE,
            _model(e20["A"], e20["B_u"], e20["B_w"]),
            {"reference": "eq. 5.20", "b_labels": "as printed"},
        ),
    ]


def seed_reference_models(session: Session, *, only_if_new_database: bool = False) -> list[str]:
    """Store the reference models that are not stored yet (by name); return the names stored.

    With ``only_if_new_database`` (the start-up import) nothing is stored unless the
    database holds no model at all, so models a user deleted do not come back.
    """
    if only_if_new_database and MODELS.count(session) > 0:
        return []
    created = []
    for seed in reference_models():
        if MODELS.get_by_name(session, seed.name) is not None:
            continue
        store_model(session, seed.sys, seed.name, source="seed", description=seed.description, meta=seed.meta)
        created.append(seed.name)
    return created
