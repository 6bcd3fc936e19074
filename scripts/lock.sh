#!/usr/bin/env bash
# Refresh the lock files from pyproject.toml, for Python 3.11 on Linux, with sha256 hashes:
#   requirements/dev.txt      everything: the service, the [dev] tools, the build backend, pip
#   requirements/runtime.txt  the service, the build backend and pip (the Dockerfile), at
#                             the versions dev.txt pins
#   bash scripts/lock.sh                      keep every pin that still fits; add what is new
#   bash scripts/lock.sh --upgrade            move everything to the newest releases
#   bash scripts/lock.sh --upgrade-package numpy   move one package (and what it needs)
# Then run `bash scripts/test.sh` (it installs the new lock) and commit requirements/.
# uv, at the version below, is installed from PyPI into a throwaway venv; nothing else is
# needed beyond Python >= 3.11 and pip. Re-running it with nothing changed changes nothing.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
source scripts/_venv.sh
UV_VERSION=0.13.15

py="$(find_python)"
work="$(mktemp -d)"
# the uv inputs sit in requirements/ for the run so that the "# via" notes name no temp path
build_in="requirements/build-system.in"
dev_pins="requirements/.dev-pins.txt"
trap 'rm -rf "$work" "$build_in" "$dev_pins"' EXIT

"$py" -m venv "$work/uv"
"$work/uv/bin/python" -m pip install --quiet --disable-pip-version-check "uv==$UV_VERSION"
uv="$work/uv/bin/uv"

mkdir -p requirements
"$py" scripts/lockfile.py build-inputs > "$build_in"
digest="$("$py" scripts/lockfile.py digest)"
common=(--generate-hashes --python-version 3.11 --python-platform linux --quiet
    --custom-compile-command "bash scripts/lock.sh")

# stamp: put the digest line first (uv keeps the pins of an existing output file as its
# preferences, so the file is rewritten in place rather than built elsewhere)
stamp() {
    { echo "# pyproject-dependencies-sha256: $digest"; grep -v '^# pyproject-dependencies-sha256:' "$1"; } > "$work/stamped"
    cat "$work/stamped" > "$1"
}

echo "lock: requirements/dev.txt" >&2
"$uv" pip compile pyproject.toml "$build_in" --extra dev "${common[@]}" "$@" -o requirements/dev.txt
stamp requirements/dev.txt

# the runtime set, constrained to the versions dev.txt chose
grep -E '^[A-Za-z0-9][A-Za-z0-9._-]*(\[[^]]*\])?==' requirements/dev.txt | sed -e 's/ *\\$//' > "$dev_pins"
echo "lock: requirements/runtime.txt" >&2
"$uv" pip compile pyproject.toml "$build_in" -c "$dev_pins" "${common[@]}" --no-annotate \
    -o requirements/runtime.txt
stamp requirements/runtime.txt

"$py" scripts/lockfile.py check
echo "lock: done; run bash scripts/test.sh, then commit requirements/" >&2
