# Sourced by scripts/demo and scripts/test: make .venv (once) and install armctl into it.
# Usage: . scripts/venv.sh [EXTRAS]   e.g. ". scripts/venv.sh test"
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PY="${PYTHON:-python3}"
if [ ! -x "$ROOT/.venv/bin/python" ]; then
  "$PY" -m venv "$ROOT/.venv"
fi
VPY="$ROOT/.venv/bin/python"
spec="$ROOT"
[ -n "${1:-}" ] && spec="$ROOT[$1]"
"$VPY" -m pip install --quiet --disable-pip-version-check -e "$spec" 2>&1 \
  | grep -v -E "^WARNING: Location .* is ignored" || true
export PATH="$ROOT/.venv/bin:$PATH"
