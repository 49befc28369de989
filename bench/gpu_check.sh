#!/usr/bin/env bash
# The GPU check: one script, under 8 minutes on one H100-class GPU, run when a GPU machine is lent.
#   bash bench/gpu_check.sh [out_dir]        (default bench/results/gpu_check)
# Prints and writes JSON: the warp backend's env steps/s with 64² and 150² onboard images at
# N = 256, 1024, 4096 random designs (physics, render and host shares; reset cost per world), the C
# backend on all CPU cores of the same machine side by side (the ratio), the warp collection's
# demonstrations/min on reach and pick, and PRISM's training samples/s (bench/gpu_train_check.py).
# Install first: pip install -e '.[dev]' (without constraints.txt: a CUDA torch on a GPU machine).
set -uo pipefail
cd "$(dirname "$0")/.."
out="${1:-bench/results/gpu_check}"
mkdir -p "$out"
py="${PYTHON:-.venv/bin/python}"
export MUJOCO_GL="${MUJOCO_GL:-egl}"
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv | tee "$out/gpu.txt"
start=$(date +%s)
# Warp compiles its CUDA kernels on the first call (cached afterwards): a small warm-up first.
timeout 240 "$py" bench/bench_warp.py --device cuda:0 --worlds 16 --image-sizes 64 --steps 2 \
  --c-steps 10 --processes 1 --out "$out/warmup.json"
timeout 200 "$py" bench/bench_warp.py --device cuda:0 --worlds 256 1024 4096 --image-sizes 64 150 \
  --steps 10 --c-steps 200 --budget-s 150 --out "$out/env.json"
timeout 90 "$py" bench/bench_warp.py --device cuda:0 --worlds 1024 --image-sizes 64 --steps 1 \
  --c-steps 10 --processes 1 --collect 1024 --budget-s 80 --out "$out/collect.json"
timeout 100 "$py" bench/gpu_train_check.py --out "$out/train.json"
echo "gpu_check: $(( $(date +%s) - start )) s; results in $out"
