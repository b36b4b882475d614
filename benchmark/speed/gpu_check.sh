#!/usr/bin/env bash
# The prepared GPU check (python -m benchmark.speed.gpu_check) for a CUDA machine that has PyTorch but no
# package index. Prepare it on a machine with one, in the repository root (both folders are git-ignored):
#   git clone https://github.com/princeton-vl/RAFT-Stereo third_party/raft-stereo
#   pip download --no-deps -d third_party/wheels kornia
#   pip download --no-deps --only-binary=:all: --python-version 3.12 --platform manylinux_2_17_x86_64 \
#       -d third_party/wheels kornia_rs          # the GPU image's Python (3.12 when this was written)
# then run, on the GPU machine, from the repository root (third_party travelling with the tree):
#   bash benchmark/speed/gpu_check.sh "$OUT"
# It writes gpu_check.json and gpu_check.md into the folder given (a few minutes on an H100).
set -euo pipefail
out=${1:?usage: bash benchmark/speed/gpu_check.sh OUT_DIR}
for need in third_party/raft-stereo/core/raft_stereo.py third_party/wheels; do
    [ -e "$need" ] || { echo "gpu_check.sh: missing $need (see the preparation steps at the top of this file)" >&2; exit 2; }
done
python3 -c "import kornia" 2>/dev/null || python3 -m pip install --no-index --no-deps -q third_party/wheels/*.whl
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv || true
PYTHONPATH=. python3 -m benchmark.speed.gpu_check --out "$out" --official-raft third_party/raft-stereo
