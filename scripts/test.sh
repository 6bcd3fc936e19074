#!/usr/bin/env bash
# Set up and run every check: the lock matches pyproject.toml, ruff, mypy on the engine, the
# engine import rule, the tests (API tests on SQLite and on PostgreSQL at 127.0.0.1:5432;
# with CI=true PostgreSQL must be reachable). Installs requirements/dev.txt (hashes checked)
# into .venv when .venv does not already hold it, and Debian's chromium for the browser
# tests when /usr/bin/chromium is missing. Extra arguments go to pytest, e.g.
# `bash scripts/test.sh tests/api -x`.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
source scripts/_venv.sh
ensure_venv
echo "== lock (requirements/*.txt match pyproject.toml)" >&2
check_lock
install_locked dev

# the browser tests drive Debian's chromium; install it when it is missing (as root), else
# say how (a failure under CI=true, where the browser tests must run)
ensure_chromium() {
    local chromium="${HILSTAB_CHROMIUM:-/usr/bin/chromium}"
    [ ! -x "$chromium" ] || return 0
    if [ "$(id -u)" -eq 0 ] && command -v apt-get >/dev/null 2>&1; then
        echo "== installing Debian's chromium (the browser tests drive it)" >&2
        DEBIAN_FRONTEND=noninteractive apt-get update -qq
        DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null
    else
        echo "test.sh: $chromium is missing and the browser tests need it;" \
            "install it as root: apt-get install -y chromium" >&2
        if [ "${CI:-}" = true ]; then return 1; fi
    fi
}
ensure_chromium

echo "== ruff" >&2
"$VENV/bin/ruff" check .
echo "== mypy app/engine" >&2
"$VENV/bin/mypy" app/engine
echo "== import-linter (the engine imports no web, database or settings code)" >&2
"$VENV/bin/lint-imports"
echo "== pytest" >&2
# One BLAS thread for the tests (the server's default too, HILSTAB_BLAS_THREADS=1): the suite is
# many small factorisations, where a second OpenBLAS thread was 5-35x slower on this 2-core kind
# of machine under load; live servers the tests start inherit it. Set it yourself to override.
export OPENBLAS_NUM_THREADS="${OPENBLAS_NUM_THREADS:-1}"
status=0
"$VENV/bin/python" -m pytest -q "$@" || status=$?
if [ "$status" -eq 5 ]; then
    echo "test.sh: pytest collected no tests; that is a failure" >&2
    exit 1
fi
exit "$status"
