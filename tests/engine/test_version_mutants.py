"""code_hash is the documented SHA-256 construction, recomputed here by hand (mutation tests)."""

from __future__ import annotations

import hashlib
from pathlib import Path

import app.engine
from app.engine.version import RELEASE, code_hash, engine_version


def by_hand(files: list[tuple[str, bytes]]) -> str:
    """SHA-256 over (8-byte big-endian length + relative POSIX path + 8-byte length + bytes), sorted by path."""
    h = hashlib.sha256()
    for rel, body in sorted(files):
        r = rel.encode()
        h.update(len(r).to_bytes(8, "big") + r + len(body).to_bytes(8, "big") + body)
    return h.hexdigest()


def tree(tmp_path: Path) -> tuple[Path, list[tuple[str, bytes]]]:
    root = tmp_path / "pkg"
    files = [("a.py", b"x = 1\n"), ("m/b.py", b""), ("m/n/c.py", b"\x00\xff" * 300)]
    for rel, body in files:
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_bytes(body)
    (root / "m" / "__pycache__").mkdir()
    (root / "m" / "__pycache__" / "d.py").write_bytes(b"not code")
    (root / "notes.txt").write_bytes(b"not python")
    return root, files


def test_the_hash_is_the_documented_construction(tmp_path: Path) -> None:
    root, files = tree(tmp_path)
    want = by_hand(files)
    assert code_hash(root) == want and code_hash(str(root)) == want
    assert len(want) == 64
    assert engine_version(root) == f"{RELEASE}+{want[:12]}"
    assert engine_version(str(root)) == f"{RELEASE}+{want[:12]}"


def test_the_default_root_is_the_engine_package() -> None:
    here = Path(app.engine.__file__).resolve().parent
    assert code_hash() == code_hash(here)
    assert engine_version() == engine_version(here) == f"{RELEASE}+{code_hash(here)[:12]}"


def test_an_empty_tree_hashes_to_the_empty_digest(tmp_path: Path) -> None:
    assert code_hash(tmp_path) == hashlib.sha256().hexdigest()
