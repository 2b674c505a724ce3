#!/usr/bin/env bash
# One device call for MPC/eval work on the offline GPU machine (Python 3.12, JAX + CUDA preinstalled):
# installs the MuJoCo wheels carried in .whlx/ (or .whl/) (the image has flax, optax, h5py, typer, rich, scipy, yaml),
# unpacks the Go2 model from .go2/, then runs the commands of the file $1, one per line (give each its own
# `timeout`); their stdout and stderr go to $OUT/log.txt, and each job writes its results under $OUT itself
# (the device returns at most 8 files). Usage: bash bench/gpu_eval.sh JOBS_FILE
set -uo pipefail
jobs=${1:?usage: gpu_eval.sh JOBS_FILE}
out=${OUT:-/tmp/out}
mkdir -p "$out" runs
wheels=.whlx; [ -d .whl ] && wheels=.whl  # .whl (bench/gpu_wheels.sh) holds .whlx's wheels too
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/site $wheels/*.whl \
  || { echo "wheel install failed" >&2; exit 1; }
export PYTHONPATH=$PWD:/tmp/site PYTHONUNBUFFERED=1 JAX_COMPILATION_CACHE_DIR=/tmp/jaxcache MUJOCO_GL=egl
mkdir -p /tmp/menagerie && tar -xJf .go2/go2.tar.xz -C /tmp/menagerie && export MENAGERIE_ROOT=/tmp/menagerie
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader
i=0
while IFS= read -r line; do
  [ -z "$line" ] || [ "${line#\#}" != "$line" ] && continue
  i=$((i + 1))
  echo "[$i] $line" >&2
  t0=$SECONDS
  echo "=== [$i] $line" >> "$out/log.txt"
  bash -c "$line" >> "$out/log.txt" 2>&1
  echo "[$i] rc=$? in $((SECONDS - t0)) s" | tee -a "$out/log.txt" >&2
done < "$jobs"
