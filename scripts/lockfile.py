"""The lock files and pyproject.toml: one digest ties them together (standard library only).

``requirements/runtime.txt`` (the service) and ``requirements/dev.txt`` (the service and the
dev tools), each with the build backend and pip, are written by ``bash scripts/lock.sh`` with
``uv pip compile --generate-hashes`` for Python 3.11 on Linux. Each starts with a line

    # pyproject-dependencies-sha256: <hex>

the sha256 of pyproject.toml's dependency tables (``requires-python``,
``[project].dependencies``, ``[project.optional-dependencies]``,
``[build-system].requires``) when it was written. ``check`` fails when that digest is not
the current one (a dependency was added, removed or changed without relocking), when a
direct dependency has no pinned line, when a pin has no hash, or when the two locks pin a
package at different versions.

    python scripts/lockfile.py digest        the current digest
    python scripts/lockfile.py check         exit 1 with the reasons when a lock is stale
    python scripts/lockfile.py build-inputs  [build-system].requires, one a line (for lock.sh)
    python scripts/lockfile.py install-inputs  what `pip install -e .` depends on (for the stamp)
"""

from __future__ import annotations

import hashlib
import json
import re
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DIGEST_PREFIX = "# pyproject-dependencies-sha256:"
LOCKS = {"runtime": "requirements/runtime.txt", "dev": "requirements/dev.txt"}
# locked beside [build-system].requires, so that installing the lock and then
# `pip install --no-deps --no-build-isolation -e .` runs nothing unlocked
BUILD_EXTRAS = ("pip",)

_NAME = re.compile(r"^\s*([A-Za-z0-9][A-Za-z0-9._-]*)")
_PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)(\[[^\]]*\])?==([^\s;\\]+)")


def canonical_name(name: str) -> str:
    """PEP 503 normalised project name (``Foo_Bar`` -> ``foo-bar``)."""
    return re.sub(r"[-_.]+", "-", name).lower()


def requirement_name(requirement: str) -> str:
    """The project name a PEP 508 requirement string names."""
    match = _NAME.match(requirement)
    if match is None:
        raise ValueError(f"not a requirement: {requirement!r}")
    return canonical_name(match.group(1))


def dependency_tables(pyproject: Path) -> dict[str, object]:
    """The parts of pyproject.toml that decide what the locks contain."""
    data = tomllib.loads(pyproject.read_text())
    project = data.get("project", {})
    optional = project.get("optional-dependencies", {})
    return {
        "requires-python": project.get("requires-python", ""),
        "dependencies": sorted(s.strip() for s in project.get("dependencies", [])),
        "optional-dependencies": {k: sorted(s.strip() for s in v) for k, v in optional.items()},
        "build-system.requires": sorted(
            s.strip() for s in data.get("build-system", {}).get("requires", [])),
    }


def install_inputs(pyproject: Path) -> str:
    """The tables an editable install of hilstab depends on, as canonical JSON.

    [project] (dependencies, entry points, version), [build-system] and [tool.setuptools]
    (packages, package data); a change elsewhere ([tool.ruff], [tool.pytest...]) needs no
    reinstall.
    """
    data = tomllib.loads(pyproject.read_text())
    parts = {"project": data.get("project", {}), "build-system": data.get("build-system", {}),
             "tool.setuptools": data.get("tool", {}).get("setuptools", {})}
    return json.dumps(parts, sort_keys=True, separators=(",", ":"))


def dependency_digest(pyproject: Path) -> str:
    """sha256 of the dependency tables, independent of order, spacing and comments."""
    text = json.dumps(dependency_tables(pyproject), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


@dataclass(frozen=True)
class Lock:
    path: Path
    digest: str | None
    pins: dict[str, str]  # canonical name -> version
    unhashed: list[str]


def read_lock(path: Path) -> Lock:
    """Parse a hashed requirements file as uv (or pip-compile) writes it."""
    digest = None
    entries: list[str] = []
    current = ""
    for line in path.read_text().splitlines():
        if line.startswith(DIGEST_PREFIX):
            digest = line[len(DIGEST_PREFIX):].strip()
            continue
        stripped = line.split("#", 1)[0].rstrip() if not line.lstrip().startswith("--hash") else line.rstrip()
        if not stripped.strip():
            continue
        current += " " + stripped.rstrip("\\").strip()
        if not stripped.endswith("\\"):
            entries.append(current.strip())
            current = ""
    if current.strip():
        entries.append(current.strip())
    pins: dict[str, str] = {}
    unhashed: list[str] = []
    for entry in entries:
        if entry.startswith("-"):
            continue  # an option line (--index-url ...)
        match = _PIN.match(entry)
        if match is None:
            unhashed.append(entry)  # not an exact pin: as bad as a missing hash
            continue
        name = canonical_name(match.group(1))
        pins[name] = match.group(3)
        if "--hash=sha256:" not in entry:
            unhashed.append(name)
    return Lock(path=path, digest=digest, pins=pins, unhashed=unhashed)


def problems(repo: Path = REPO) -> list[str]:
    """Every reason the locks under ``repo`` do not match its pyproject.toml (empty: fine)."""
    pyproject = repo / "pyproject.toml"
    want = dependency_digest(pyproject)
    tables = dependency_tables(pyproject)
    runtime_names = {requirement_name(r) for r in tables["dependencies"]}  # type: ignore[union-attr]
    runtime_names |= {requirement_name(r) for r in tables["build-system.requires"]}  # type: ignore[union-attr]
    runtime_names |= set(BUILD_EXTRAS)
    dev_names = set(runtime_names)
    for reqs in tables["optional-dependencies"].values():  # type: ignore[union-attr]
        dev_names |= {requirement_name(r) for r in reqs}
    found: list[str] = []
    locks: dict[str, Lock] = {}
    for key, rel in LOCKS.items():
        path = repo / rel
        if not path.exists():
            found.append(f"{rel} is missing")
            continue
        lock = locks[key] = read_lock(path)
        if lock.digest is None:
            found.append(f"{rel} has no '{DIGEST_PREFIX}' line")
        elif lock.digest != want:
            found.append(f"{rel} was locked for other dependencies than pyproject.toml lists now")
        names = runtime_names if key == "runtime" else dev_names
        missing = sorted(names - set(lock.pins))
        if missing:
            found.append(f"{rel} does not pin {', '.join(missing)}")
        if lock.unhashed:
            found.append(f"{rel} has entries without a sha256 hash: {', '.join(lock.unhashed)}")
    if "runtime" in locks and "dev" in locks:
        dev_pins = locks["dev"].pins
        differ = sorted(f"{n} {v} vs {dev_pins.get(n, 'absent')}"
                        for n, v in locks["runtime"].pins.items() if dev_pins.get(n) != v)
        if differ:
            found.append("runtime.txt and dev.txt disagree: " + "; ".join(differ))
    return found


def main(argv: list[str]) -> int:
    command = argv[0] if argv else "check"
    if command == "digest":
        print(dependency_digest(REPO / "pyproject.toml"))
        return 0
    if command == "install-inputs":
        print(install_inputs(REPO / "pyproject.toml"))
        return 0
    if command == "build-inputs":
        data = tomllib.loads((REPO / "pyproject.toml").read_text())
        for requirement in data.get("build-system", {}).get("requires", []):
            print(requirement)
        for name in BUILD_EXTRAS:
            print(name)
        return 0
    if command == "check":
        found = problems(REPO)
        for problem in found:
            print(f"lock: {problem}", file=sys.stderr)
        if found:
            print("lock: the lock files are stale; refresh them with `bash scripts/lock.sh` "
                  "and commit requirements/", file=sys.stderr)
            return 1
        return 0
    print(__doc__, file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
