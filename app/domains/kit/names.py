"""Names of stored objects: free names with `` (2)``, `` (3)``... suffixes, within a column's length."""

from __future__ import annotations

from collections.abc import Callable


def unique_name(base: str, taken: Callable[[str], bool], max_length: int) -> str:
    """``base``, or ``base (2)``, ``base (3)``... whichever is free, never longer than ``max_length``.

    The base is shortened just enough for its suffix to fit the column (a name column of
    ``String(200)`` gives ``max_length=200``), so a long derived name stays storable on
    PostgreSQL, which refuses an over-long value where SQLite would keep it.
    """
    name = base[:max_length]
    k = 1
    while taken(name):
        k += 1
        suffix = f" ({k})"
        name = base[: max_length - len(suffix)] + suffix
    return name
