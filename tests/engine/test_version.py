"""The engine version carries a hash of the engine's code, so the analysis cache key follows the code."""

from __future__ import annotations

import shutil
from pathlib import Path

import app.engine
from app.engine import ENGINE_VERSION
from app.engine.version import RELEASE, code_hash, engine_version

ENGINE_DIR = Path(app.engine.__file__).resolve().parent


def _copy(tmp_path: Path) -> Path:
    dst = tmp_path / "engine"
    shutil.copytree(ENGINE_DIR, dst, ignore=shutil.ignore_patterns("__pycache__"))
    return dst


def test_the_version_is_the_release_plus_the_hash_of_the_installed_code() -> None:
    assert ENGINE_VERSION == f"{RELEASE}+{code_hash(ENGINE_DIR)[:12]}"
    assert ENGINE_VERSION.startswith(RELEASE + "+") and len(ENGINE_VERSION) <= 32  # the column is String(32)


def test_a_copy_of_the_engine_hashes_alike_wherever_it_lives(tmp_path: Path) -> None:
    assert engine_version(_copy(tmp_path)) == ENGINE_VERSION


def changed_copy(tmp_path: Path) -> Path:
    """A copy of the engine with one byte of one module changed."""
    copy = _copy(tmp_path)
    target = copy / "stability" / "bmax.py"
    data = bytearray(target.read_bytes())
    i = data.index(b"def b_max")
    data[i + 4] = ord("B")  # b_max -> B_max: one byte
    target.write_bytes(bytes(data))
    return copy


def test_one_changed_byte_gives_a_new_version(tmp_path: Path) -> None:
    assert engine_version(changed_copy(tmp_path)) != ENGINE_VERSION


def test_a_new_or_renamed_file_changes_the_hash_and_caches_do_not(tmp_path: Path) -> None:
    copy = _copy(tmp_path)
    before = code_hash(copy)
    (copy / "core" / "__pycache__").mkdir(exist_ok=True)
    (copy / "core" / "__pycache__" / "x.cpython-312.pyc").write_bytes(b"\x00")
    assert code_hash(copy) == before  # compiled caches are not code
    (copy / "core" / "frequency.py").rename(copy / "core" / "frequency2.py")
    assert code_hash(copy) != before
