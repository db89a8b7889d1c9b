#!/usr/bin/env bash
# The device check (gpu.py) from a fresh checkout: installs the package and
# JAX's CUDA plugin only if they are missing, then writes OUT_DIR/gpu.json.
set -euo pipefail
cd "$(dirname "$0")/../.."
out="${1:-${OUT:-results_gpu}}"
python -c "import emps_jax" 2>/dev/null || pip install -q -e .
if command -v nvidia-smi >/dev/null && ! python -c "import jax; jax.devices('gpu')" 2>/dev/null; then
  v=$(python -c "import jax; print(jax.__version__)")
  pip install -q "jax[cuda12]==$v"
fi
python experiments/multi_device/gpu.py "$out"
