#!/usr/bin/env bash
# Sets everything up (scripts/setup.sh) and runs the demo: bodies dropped into a box, VTK in out/demo.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
exec .venv/bin/grainbreak demo "$@"
