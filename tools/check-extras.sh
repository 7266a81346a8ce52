#!/usr/bin/env bash
# Each machine's install, checked: a fresh venv per runtime with only its extra, from the
# local wheel, then its command's --help and a start-up import. Proves that the drone's
# companion installs without PyBullet, matplotlib or transformers, and the edge without
# PyBullet or MAVSDK; neither installs Rerun (the viewer extra).
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3.11}
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
"$PYTHON" -m pip wheel --quiet --no-deps --wheel-dir "$WORK/dist" . >/dev/null 2> >(grep -v "^WARNING: Location" >&2)
WHEEL=$(ls "$WORK"/dist/codrone-*.whl)

check() {  # extra, command, importable module, modules that must be absent...
  local extra=$1 command=$2 module=$3; shift 3
  local venv="$WORK/$extra" start=$SECONDS
  "$PYTHON" -m venv "$venv"
  "$venv/bin/python" -m pip install --quiet torch==2.13.0 >/dev/null 2> >(grep -v "^WARNING: Location" >&2)
  "$venv/bin/python" -m pip install --quiet "$WHEEL[$extra]" >/dev/null 2> >(grep -v "^WARNING: Location" >&2)
  "$venv/bin/codrone" "$command" --help >/dev/null 2> >(grep -v "^WARNING: Location" >&2)
  "$venv/bin/python" -c "import $module"
  for absent in "$@"; do
    if "$venv/bin/python" -c "import $absent" 2>/dev/null; then
      echo "FAIL [$extra]: $absent is installed but the $extra extra must not need it"; exit 1
    fi
  done
  echo "ok   [$extra]: codrone $command --help, import $module; absent: $*" \
       "($(du -sm "$venv" | cut -f1) MB, $((SECONDS - start)) s)"
}

check companion companion companion.app pybullet matplotlib transformers pymavlink rerun
check edge edge edge.service pybullet mavsdk matplotlib rerun
