#!/usr/bin/env bash
# Sets everything up (scripts/setup.sh) and runs the paper's two experiments in their quick presets:
# single-grain crushing (Fig. 3: out/crush, under a minute) and the oedometer (Figs. 4-9:
# out/oedometer, a few minutes). Each writes its HDF5 results, CSV tables and PNG figures.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/setup.sh
.venv/bin/grainbreak crush --preset quick --out out/crush "$@"
.venv/bin/grainbreak oedometer --preset quick --out out/oedometer
