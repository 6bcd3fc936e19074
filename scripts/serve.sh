#!/usr/bin/env bash
# Set up and run hilstab on the embedded SQLite database: http://127.0.0.1:8000
#   creates .venv (Python >= 3.11), installs the locked runtime set requirements/runtime.txt
#   (hashes checked; skipped when .venv already holds it) and hilstab, migrates the database
#   in HILSTAB_DATA_DIR (default ~/.local/share/hilstab) and serves; a new database gets the
#   reference models on first start (models you delete later do not come back).
# Environment: HILSTAB_HOST (127.0.0.1), HILSTAB_PORT (8000), any HILSTAB_* setting.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
source scripts/_venv.sh
ensure_venv
check_lock
install_locked runtime
"$VENV/bin/hilstab" db upgrade
exec "$VENV/bin/hilstab" serve --host "${HILSTAB_HOST:-127.0.0.1}" --port "${HILSTAB_PORT:-8000}"
