"""Provenance links between stored objects (model, rig, measurement, controller, analysis).

A model's main parent is in its own columns (``parent_id``, ``rig_id``, ``measurement_id``);
further parents (an augmented model from a model *and* a measurement, a calibrated rig
from a measurement) are links. Deleting an object that is a link's parent is refused
(409) by the owning domain's delete; deleting the child removes its links.
"""

from __future__ import annotations

from sqlalchemy import delete, select
from sqlalchemy.orm import Session

from app.db.tables import OBJECT_KINDS, ProvenanceLink


def add_link(
    session: Session, child_kind: str, child_id: int, parent_kind: str, parent_id: int,
    relation: str = "derived_from",
) -> ProvenanceLink:
    """Record that ``child`` was derived from ``parent`` (idempotent)."""
    for kind in (child_kind, parent_kind):
        if kind not in OBJECT_KINDS:
            raise ValueError(f"unknown object kind {kind!r}; expected one of {OBJECT_KINDS}")
    existing = session.scalars(
        select(ProvenanceLink).where(
            ProvenanceLink.child_kind == child_kind, ProvenanceLink.child_id == child_id,
            ProvenanceLink.parent_kind == parent_kind, ProvenanceLink.parent_id == parent_id,
            ProvenanceLink.relation == relation,
        )
    ).first()
    if existing is not None:
        return existing
    link = ProvenanceLink(
        child_kind=child_kind, child_id=child_id, parent_kind=parent_kind, parent_id=parent_id, relation=relation
    )
    session.add(link)
    session.flush()
    return link


def _linked(session: Session, kind: str, id_: int, *, of_child: bool) -> list[dict[str, object]]:
    """The other ends of the links whose child (``of_child``) or parent is ``kind`` ``id_``, oldest first."""
    this, other = ("child", "parent") if of_child else ("parent", "child")
    rows = session.scalars(
        select(ProvenanceLink)
        .where(getattr(ProvenanceLink, f"{this}_kind") == kind, getattr(ProvenanceLink, f"{this}_id") == id_)
        .order_by(ProvenanceLink.id)
    ).all()
    return [{"kind": getattr(r, f"{other}_kind"), "id": getattr(r, f"{other}_id"), "relation": r.relation}
            for r in rows]


def parents(session: Session, child_kind: str, child_id: int) -> list[dict[str, object]]:
    """The linked parents of an object: ``[{"kind", "id", "relation"}]``."""
    return _linked(session, child_kind, child_id, of_child=True)


def children(session: Session, parent_kind: str, parent_id: int) -> list[dict[str, object]]:
    """The objects linked as derived from this one: ``[{"kind", "id", "relation"}]``."""
    return _linked(session, parent_kind, parent_id, of_child=False)


def remove_links_of_child(session: Session, child_kind: str, child_id: int) -> None:
    session.execute(
        delete(ProvenanceLink).where(ProvenanceLink.child_kind == child_kind, ProvenanceLink.child_id == child_id)
    )
