#!/usr/bin/env bash
# COMET's paper-size collection and learner on one CUDA GPU (benchmarks/gpu_check.py),
# under 5 minutes; run from the repository root on a machine with a GPU and the CUDA
# build of torch (make TORCH="torch==2.13.0 --index-url https://download.pytorch.org/whl/cu128").
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
timeout 300 "$PY" benchmarks/gpu_check.py --device cuda "$@"
