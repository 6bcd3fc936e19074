"""The lock files: they match pyproject.toml, pin everything with hashes, and are what gets installed.

``scripts/lockfile.py check`` is what scripts/test.sh runs before installing; these tests
show it passes on the committed locks and fails when pyproject.toml gains, loses or changes
a dependency without `bash scripts/lock.sh`, or when a lock is edited by hand. The install
stamp (scripts/_venv.sh) is checked with a stand-in python that records what pip would run.
"""

from __future__ import annotations

import importlib.util
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from packaging.requirements import Requirement
from packaging.version import Version

REPO = Path(__file__).resolve().parents[1]


def _load_lockfile():  # type: ignore[no-untyped-def]
    spec = importlib.util.spec_from_file_location("hilstab_lockfile", REPO / "scripts" / "lockfile.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look the module up by name
    spec.loader.exec_module(module)
    return module


lockfile = _load_lockfile()


@pytest.fixture
def repo_copy(tmp_path: Path) -> Path:
    """pyproject.toml, requirements/ and scripts/ of this checkout in a scratch folder."""
    shutil.copy(REPO / "pyproject.toml", tmp_path / "pyproject.toml")
    shutil.copytree(REPO / "requirements", tmp_path / "requirements")
    shutil.copytree(REPO / "scripts", tmp_path / "scripts", ignore=shutil.ignore_patterns("__pycache__"))
    return tmp_path


def check(repo: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, str(repo / "scripts" / "lockfile.py"), "check"],
                          capture_output=True, text=True, timeout=60)


def add_to_list(pyproject: Path, anchor: str, line: str) -> None:
    text = pyproject.read_text()
    assert text.count(anchor) == 1, anchor
    pyproject.write_text(text.replace(anchor, anchor + "\n" + line))


def test_committed_locks_match_pyproject() -> None:
    assert lockfile.problems(REPO) == []
    result = check(REPO)
    assert result.returncode == 0, result.stderr


def test_adding_a_runtime_dependency_without_relocking_fails(repo_copy: Path) -> None:
    add_to_list(repo_copy / "pyproject.toml", "dependencies = [", '    "leftpad-hilstab-test>=1.0",')
    result = check(repo_copy)
    assert result.returncode == 1
    assert "requirements/runtime.txt does not pin leftpad-hilstab-test" in result.stderr
    assert "other dependencies than pyproject.toml lists" in result.stderr
    assert "bash scripts/lock.sh" in result.stderr


def test_adding_a_dev_dependency_without_relocking_fails(repo_copy: Path) -> None:
    add_to_list(repo_copy / "pyproject.toml", "dev = [", '    "leftpad-hilstab-test>=1.0",')
    found = lockfile.problems(repo_copy)
    assert "requirements/dev.txt does not pin leftpad-hilstab-test" in found
    assert any("requirements/runtime.txt was locked for other" in f for f in found)


def test_changing_a_bound_without_relocking_fails(repo_copy: Path) -> None:
    pyproject = repo_copy / "pyproject.toml"
    text = pyproject.read_text()
    assert '"numpy>=2.0",' in text
    pyproject.write_text(text.replace('"numpy>=2.0",', '"numpy>=2.0,<3",'))
    assert check(repo_copy).returncode == 1


def test_reordering_and_other_tables_do_not_count_as_changes(repo_copy: Path) -> None:
    pyproject = repo_copy / "pyproject.toml"
    text = pyproject.read_text()
    first, rest = text.split("dependencies = [\n", 1)
    body, tail = rest.split("\n]", 1)
    lines = body.splitlines()
    pyproject.write_text(first + "dependencies = [\n" + "\n".join(reversed(lines)) + "\n]" + tail
                         + "\n[tool.hilstab-test]\nsetting = 1\n")
    assert lockfile.problems(repo_copy) == []


def test_a_pin_without_hashes_or_disagreeing_locks_fail(repo_copy: Path) -> None:
    dev = repo_copy / "requirements" / "dev.txt"
    lines = dev.read_text().splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.startswith("numpy=="))
    end = start + 1
    while lines[end].lstrip().startswith("--hash"):
        end += 1
    version = lines[start].split("==")[1].split()[0]
    lines[start:end] = [f"numpy=={version}"]
    dev.write_text("\n".join(lines) + "\n")
    assert any("without a sha256 hash: numpy" in f for f in lockfile.problems(repo_copy))
    bumped = Version(version)
    lines[start] = f"numpy=={bumped.major}.{bumped.minor}.{bumped.micro + 1} --hash=sha256:{'0' * 64}"
    dev.write_text("\n".join(lines) + "\n")
    assert any("runtime.txt and dev.txt disagree: numpy" in f for f in lockfile.problems(repo_copy))


def test_every_direct_dependency_is_pinned_inside_its_declared_range() -> None:
    import tomllib

    data = tomllib.loads((REPO / "pyproject.toml").read_text())
    pins = lockfile.read_lock(REPO / "requirements" / "dev.txt").pins
    runtime = lockfile.read_lock(REPO / "requirements" / "runtime.txt").pins
    wanted = list(data["project"]["dependencies"]) + list(data["build-system"]["requires"])
    for extra in data["project"]["optional-dependencies"].values():
        wanted += extra
    for text in wanted:
        req = Requirement(text)
        name = lockfile.canonical_name(req.name)
        assert req.specifier.contains(pins[name], prereleases=True), (text, pins[name])
    for text in data["project"]["dependencies"]:
        name = lockfile.canonical_name(Requirement(text).name)
        assert runtime[name] == pins[name]


def test_the_scripts_and_the_image_install_the_lock() -> None:
    venv = (REPO / "scripts" / "_venv.sh").read_text()
    assert '--require-hashes -r "requirements/$set.txt"' in venv
    assert "--no-deps --no-build-isolation -e ." in venv
    test_sh = (REPO / "scripts" / "test.sh").read_text()
    assert test_sh.index("check_lock") < test_sh.index("install_locked dev") < test_sh.index("-m pytest")
    assert "install_locked runtime" in (REPO / "scripts" / "serve.sh").read_text()
    dockerfile = (REPO / "Dockerfile").read_text()
    assert "pip install --require-hashes -r requirements/runtime.txt" in dockerfile
    assert "--no-deps --no-build-isolation" in dockerfile
    assert "pip install ." not in dockerfile  # an unlocked resolve from pyproject.toml


FAKE_PYTHON = f"""#!/bin/sh
if [ "$1" = "-c" ]; then exit 0; fi
case "$1" in *lockfile.py) exec {sys.executable} "$@";; esac
echo "$@" >> "$PIP_LOG"
"""


def run_install(repo: Path, venv: Path, which: str) -> list[str]:
    """Source _venv.sh in ``repo`` and run install_locked with a stand-in python; pip's calls."""
    log = repo / "pip.log"
    log.unlink(missing_ok=True)
    env = dict(os.environ, HILSTAB_VENV=str(venv), PIP_LOG=str(log))
    subprocess.run(["bash", "-c", f"set -euo pipefail; source scripts/_venv.sh; install_locked {which}"],
                   cwd=repo, env=env, check=True, capture_output=True, text=True, timeout=60)
    return log.read_text().splitlines() if log.exists() else []


def fake_venv(path: Path) -> Path:
    (path / "bin").mkdir(parents=True)
    python = path / "bin" / "python"
    python.write_text(FAKE_PYTHON)
    python.chmod(0o755)
    return path


def test_install_runs_once_per_lock_and_again_when_it_changes(repo_copy: Path) -> None:
    venv = fake_venv(repo_copy / "venv")
    calls = run_install(repo_copy, venv, "dev")
    assert len(calls) == 2
    assert "--require-hashes -r requirements/dev.txt" in calls[0]
    assert "--no-deps --no-build-isolation -e ." in calls[1]
    assert run_install(repo_copy, venv, "dev") == []       # the stamp matches: nothing to do
    assert run_install(repo_copy, venv, "runtime") == []   # dev.txt holds the runtime set
    with (repo_copy / "requirements" / "dev.txt").open("a") as f:
        f.write("# relocked\n")
    assert len(run_install(repo_copy, venv, "dev")) == 2   # a changed lock installs again
    other = fake_venv(repo_copy / "fresh-venv")            # a fresh clone's new venv
    assert "--require-hashes -r requirements/runtime.txt" in run_install(repo_copy, other, "runtime")[0]
    pyproject = repo_copy / "pyproject.toml"
    with pyproject.open("a") as f:
        f.write("\n[tool.hilstab-test]\nsetting = 1\n")     # a tool's settings: no reinstall
    assert run_install(repo_copy, other, "runtime") == []
    text = pyproject.read_text()                             # a new entry point: reinstall
    anchor = 'hilstab = "app.cli.main:main"'
    assert text.count(anchor) == 1
    pyproject.write_text(text.replace(anchor, anchor + '\nhilstab-test = "app.cli.main:main"'))
    assert len(run_install(repo_copy, other, "runtime")) == 2
