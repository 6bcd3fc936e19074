"""The engine's version: the release number and a content hash of the engine's code.

The analysis cache keys a stored result on ``ENGINE_VERSION``; a hand-kept number goes
stale the moment someone changes a formula and forgets to bump it, and the cache then
serves results the current code would not give. So the version carries a hash of every
``.py`` file of this package (sorted relative paths and bytes), computed once at import:
any change to the engine's code gives a new version and hence new cache keys.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

#: The engine's release number (the part a person sets).
RELEASE = "0.1.0"

#: Hex digits of the code hash kept in :data:`ENGINE_VERSION`.
HASH_DIGITS = 12


def code_hash(root: Path | str | None = None) -> str:
    """SHA-256 over the ``.py`` files below ``root`` (default: this package).

    Each file contributes its path relative to ``root`` (POSIX separators) and its bytes,
    in sorted path order, each part length-prefixed so that no two different trees hash
    alike by shifting bytes between a name and a body. ``__pycache__`` is not read.
    """
    base = Path(root) if root is not None else Path(__file__).resolve().parent
    digest = hashlib.sha256()
    files = sorted(p for p in base.rglob("*.py") if "__pycache__" not in p.parts)
    for path in files:
        rel = path.relative_to(base).as_posix().encode()
        body = path.read_bytes()
        digest.update(len(rel).to_bytes(8, "big") + rel + len(body).to_bytes(8, "big") + body)
    return digest.hexdigest()


def engine_version(root: Path | str | None = None) -> str:
    """``"<RELEASE>+<first HASH_DIGITS hex digits of code_hash(root)>"``."""
    return f"{RELEASE}+{code_hash(root)[:HASH_DIGITS]}"


#: The version stored with every analysis result and shown by ``/healthz``.
ENGINE_VERSION = engine_version()
