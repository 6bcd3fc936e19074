# Sourced by serve.sh, test.sh and lock.sh: make .venv with Python >= 3.11 if it is missing
# and install the locked dependency set into it (requirements/<set>.txt, hashes required),
# skipping the install when .venv already holds exactly that lock.
VENV="${HILSTAB_VENV:-.venv}"

find_python() {
    for candidate in "${PYTHON:-}" python3.11 python3.12 python3.13 python3; do
        [ -n "$candidate" ] || continue
        if command -v "$candidate" >/dev/null 2>&1 &&
            "$candidate" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else 1)' 2>/dev/null; then
            echo "$candidate"
            return 0
        fi
    done
    echo "hilstab needs Python 3.11 or newer (set PYTHON=/path/to/python3.11)" >&2
    return 1
}

ensure_venv() {
    if [ ! -x "$VENV/bin/python" ]; then
        local py
        py="$(find_python)"
        echo "creating $VENV with $py" >&2
        "$py" -m venv "$VENV"
    fi
    if ! "$VENV/bin/python" -c 'import sys; sys.exit(0 if sys.version_info[:2] == (3, 11) else 1)'; then
        echo "note: the lock is made for Python 3.11; $VENV has $("$VENV/bin/python" -V 2>&1)" >&2
    fi
}

# check_lock: fail (exit 1, with the reason) when requirements/*.txt do not match pyproject.toml
check_lock() {
    "$VENV/bin/python" scripts/lockfile.py check
}

# the stamp of one lock: its content and the parts of pyproject.toml that `pip install -e .`
# depends on ([project], [build-system], [tool.setuptools]: entry points, package data)
lock_stamp() {
    { cat "requirements/$1.txt"; "$VENV/bin/python" scripts/lockfile.py install-inputs; } |
        sha256sum | cut -d' ' -f1
}

# install_locked runtime|dev: pip install --require-hashes the lock, then hilstab itself
# (editable, no dependencies, with the locked setuptools); a stamp in the venv records what
# was installed, so a second run with the same lock and pyproject.toml installs nothing.
install_locked() {
    local set="$1" stamp="$VENV/.hilstab-lock-$1" want
    want="$(lock_stamp "$set")"
    if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then
        return 0
    fi
    echo "installing requirements/$set.txt into $VENV (hashes checked)" >&2
    # (a machine whose pip.conf names a local index that lacks most packages makes pip warn
    # once per package; those lines are dropped, everything else pip says is kept)
    "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check \
        --require-hashes -r "requirements/$set.txt" \
        2> >(grep -v "is ignored: it is neither a file nor a directory" >&2)
    "$VENV/bin/python" -m pip install --quiet --disable-pip-version-check \
        --no-deps --no-build-isolation -e . \
        2> >(grep -v "is ignored: it is neither a file nor a directory" >&2)
    echo "$want" > "$stamp"
    if [ "$set" = dev ]; then
        # dev.txt pins every runtime package at the runtime version (lockfile.py checks it)
        lock_stamp runtime > "$VENV/.hilstab-lock-runtime"
    fi
}
