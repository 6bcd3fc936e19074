"""The SQL every stored kind shares, written once.

:class:`Repository` is bound to one table and the kind's name (``"model"``, as in
provenance links and 404 messages). It gives ``get``/``get_or_404``, names
(``get_by_name``, ``name_taken``, ``unique_name``), ``add``, one page of rows with the
total, the dependants that keep a row from being deleted (foreign keys and provenance
links) and the guarded delete (409 while dependants exist). Only repositories speak SQL.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any, Generic, TypeVar

from sqlalchemy import ColumnElement, Select, func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import InstrumentedAttribute, Session, load_only

from app.db.base import Base
from app.db.session import begin_write
from app.db.tables import ProvenanceLink
from app.domains.errors import ConflictError, not_found
from app.domains.kit.names import unique_name
from app.domains.provenance import remove_links_of_child

RowT = TypeVar("RowT", bound=Base)

#: The escape character of :func:`contains_ci` patterns.
LIKE_ESCAPE = "\\"


def like_escape(text: str) -> str:
    """``text`` with LIKE's wildcards (``%``, ``_``) and the escape character made literal."""
    return text.replace(LIKE_ESCAPE, LIKE_ESCAPE * 2).replace("%", LIKE_ESCAPE + "%").replace("_", LIKE_ESCAPE + "_")


def contains_ci(column: Any, part: str) -> ColumnElement[bool]:
    """Case-insensitive "``column`` contains ``part``", wildcards in ``part`` taken literally."""
    return func.lower(column).like(f"%{like_escape(part.lower())}%", escape=LIKE_ESCAPE)


def equal_to(*pairs: tuple[Any, Any]) -> list[ColumnElement[bool]]:
    """``column == value`` for every pair whose value is given (not None)."""
    return [col == value for col, value in pairs if value is not None]


class Repository(Generic[RowT]):
    """Rows of one table.

    Parameters
    ----------
    table
        The mapped class (``Model``).
    kind
        Its name in messages and provenance links (``"model"``).
    summary_columns
        Columns a listing loads (the large matrix columns left out).
    load_options
        Loader options of :meth:`get` (``selectinload(Measurement.sets)``).
    children
        ``(kind, foreign key)`` pairs of rows derived from this one, e.g.
        ``("controller", Controller.model_id)``; with the provenance links whose parent
        is the row, they are its dependants and block its delete.
    """

    def __init__(
        self, table: type[RowT], kind: str, *, summary_columns: Sequence[Any] = (),
        children: Sequence[tuple[str, InstrumentedAttribute[Any]]] = (), load_options: Sequence[Any] = (),
    ) -> None:
        self.table = table
        self.load_options = tuple(load_options)
        self.kind = kind
        self.summary_columns = tuple(summary_columns)
        self.children = tuple(children)

    # ----------------------------------------------------------------- single rows

    def get(self, session: Session, id_: int) -> RowT | None:
        return session.get(self.table, id_, options=self.load_options or None)

    def get_or_404(self, session: Session, id_: int, field: str = "id") -> RowT:
        """The row ``id_``; :class:`NotFoundError` (404) naming ``field`` if there is none."""
        row = self.get(session, id_)
        if row is None:
            raise not_found(self.kind, id_, field=field)
        return row

    def add(self, session: Session, row: RowT) -> RowT:
        session.add(row)
        session.flush()
        return row

    def count(self, session: Session) -> int:
        return int(session.scalar(select(func.count()).select_from(self.table)) or 0)

    # ----------------------------------------------------------------- names

    @property
    def name_length(self) -> int:
        """The length of the ``name`` column (``String(200)``: 200)."""
        length = self.table.__table__.c["name"].type.length  # type: ignore[attr-defined]
        return int(length)

    def get_by_name(self, session: Session, name: str) -> RowT | None:
        stmt = select(self.table).where(self._col("name") == name)
        if self.summary_columns:
            stmt = stmt.options(load_only(*self.summary_columns))
        return session.scalars(stmt).first()

    def name_taken(self, session: Session, name: str) -> bool:
        return session.scalars(select(self._col("id")).where(self._col("name") == name)).first() is not None

    def unique_name(self, session: Session, base: str) -> str:
        """``base``, or ``base (2)``... whichever is free, within the name column's length."""
        return unique_name(base, lambda n: self.name_taken(session, n), self.name_length)

    def add_unique(self, session: Session, row: RowT, base: str, attempts: int = 16) -> RowT:
        """Insert ``row`` under ``base`` or the first free ``base (k)``, atomically.

        The free name is chosen, then inserted in a savepoint; when a concurrent
        transaction took that name meanwhile (the unique constraint fires), the savepoint
        is rolled back and the next free name is tried. A server-chosen name is therefore
        never a 409 (16 identical unnamed requests at once get 16 names).
        """
        begin_write(session)  # SQLite: the savepoint below must nest in the request's transaction
        for _ in range(attempts):
            row.name = self.unique_name(session, base)  # type: ignore[attr-defined]
            try:
                with session.begin_nested():
                    session.add(row)
                    session.flush()
                return row
            except IntegrityError:
                if not self.name_taken(session, row.name):  # type: ignore[attr-defined]
                    raise  # another constraint: not a name race
        raise ConflictError(f"no free name like {base!r} after {attempts} attempts; give a name", field="name")

    def check_name_free(self, session: Session, name: str) -> None:
        """409 naming ``name`` when a row of this kind already has it."""
        existing = self.get_by_name(session, name)
        if existing is not None:
            raise ConflictError(
                f"a {self.kind} named {name!r} already exists (id {existing.id})",  # type: ignore[attr-defined]
                field="name",
            )

    # ----------------------------------------------------------------- pages

    def page(
        self, session: Session, conds: Iterable[ColumnElement[bool]] = (), *, limit: int, offset: int,
        base: Select[Any] | None = None,
    ) -> tuple[list[RowT], int]:
        """One page of rows matching ``conds``, oldest (lowest id) first, and the total count.

        ``base`` replaces ``select(table)`` (a join, say); listings load the summary columns.
        """
        stmt = (base if base is not None else select(self.table)).where(*conds)
        total = session.scalar(select(func.count()).select_from(stmt.subquery())) or 0
        if self.summary_columns:
            stmt = stmt.options(load_only(*self.summary_columns))
        rows = session.scalars(stmt.order_by(self._col("id")).limit(limit).offset(offset)).all()
        return list(rows), int(total)

    # ----------------------------------------------------------------- dependants, delete

    def dependants(self, session: Session, id_: int) -> dict[str, list[int]]:
        """What was derived from row ``id_``, by kind: ``{"model": [ids], "controller": [ids], ...}``."""
        out: dict[str, list[int]] = {}
        for kind, fk in self.children:
            child_id = fk.class_.id
            out[kind] = list(session.scalars(select(child_id).where(fk == id_).order_by(child_id)).all())
        links = session.execute(
            select(ProvenanceLink.child_kind, ProvenanceLink.child_id)
            .where(ProvenanceLink.parent_kind == self.kind, ProvenanceLink.parent_id == id_)
            .order_by(ProvenanceLink.child_kind, ProvenanceLink.child_id)
        ).all()
        for kind, child in links:
            if child not in out.setdefault(kind, []):
                out[kind].append(child)
        return {k: v for k, v in out.items() if v}

    def delete(self, session: Session, row: RowT) -> None:
        """Delete ``row`` and the provenance links that name it as the child."""
        remove_links_of_child(session, self.kind, row.id)  # type: ignore[attr-defined]
        session.delete(row)
        session.flush()

    def delete_guarded(self, session: Session, id_: int) -> None:
        """Delete row ``id_``: 404 if unknown, 409 while anything derived from it is stored."""
        row = self.get_or_404(session, id_)
        deps = self.dependants(session, id_)
        if deps:
            what = "; ".join(f"{kind} {', '.join(str(i) for i in ids)}" for kind, ids in deps.items())
            raise ConflictError(
                f"{self.kind} {id_} cannot be deleted while objects derived from it are stored ({what}); "
                "delete those first",
                field="id",
            )
        self.delete(session, row)

    def _col(self, name: str) -> Any:
        return getattr(self.table, name)

