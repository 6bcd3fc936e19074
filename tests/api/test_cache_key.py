"""The analysis cache key follows the engine's code: a changed engine never serves an old result."""

from __future__ import annotations

from pathlib import Path

from app.domains.analyses.service import Subjects, request_hash
from app.engine import ENGINE_VERSION
from app.engine.version import engine_version
from tests.engine.test_version import changed_copy


def test_a_changed_engine_gives_a_different_cache_key(tmp_path: Path) -> None:
    changed = engine_version(changed_copy(tmp_path))
    req, subjects = {"output": "y_t", "input": "w"}, Subjects(model_id=1)
    current = request_hash("stability", subjects, req)
    assert request_hash("stability", subjects, req, ENGINE_VERSION) == current  # the default is the running engine
    assert request_hash("stability", subjects, req, changed) != current
