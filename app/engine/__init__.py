"""The numerical core of hilstab.

A pure library: numpy, scipy, python-control and cvxpy in, arrays and small frozen
dataclasses out. Nothing here imports the web layer, the database or the settings
(an import-linter contract in ``pyproject.toml`` enforces this in the test run).

``ENGINE_VERSION`` is the release number plus a hash of the engine's code
(:mod:`app.engine.version`): the analysis cache keys on it, so changed code never
serves a result stored by the old code.
"""

from app.engine.version import ENGINE_VERSION

__all__ = ["ENGINE_VERSION"]
