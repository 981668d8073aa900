#!/usr/bin/env bash
# The GPU measurements of docs/gpu.md, for a machine with a GPU and nothing else (no Rust, no
# network; PyTorch is there). Runs the binaries that scripts/gpu-bundle built and packed into
# gpu-bundle/: the wgpu test set, `bench train` at the small and paper presets beside PyTorch
# on the same GPU, and `bench plan --preset paper` beside PyTorch eager and torch.compile.
# Every measurement goes to OUT (default: $OUT, else ./gpu-check-out) as JSON and a log.
#
#   bash scripts/gpu-check.sh [--quick] [OUT]
#
# --quick: the same steps at toy sizes (tiny preset, small budgets), for a software Vulkan
# driver such as Mesa's lavapipe, where the full sizes would take hours; CI-sized.
# Budget: the steps' time limits add up to 8 minutes (90 s for the tests, 130 s per benchmark);
# a step past its limit is reported as failed with what it printed. Not yet timed on a GPU.
set -uo pipefail
cd "$(dirname "$0")/.."
quick=0
if [ "${1:-}" = "--quick" ]; then quick=1; shift; fi
out="${1:-${OUT:-gpu-check-out}}"
mkdir -p "$out"
log="$out/gpu-check.log"
: > "$log"
say() { echo "gpu-check: $*" | tee -a "$log"; }
bundle=gpu-bundle
for f in fastlewm.xz wgpu-tests.xz; do
  [ -f "$bundle/$f" ] || { say "missing $bundle/$f: run scripts/gpu-bundle first"; exit 1; }
done
bin=$(mktemp -d /tmp/fastlewm-gpu-XXXXXX)
trap 'rm -rf "$bin"' EXIT
xz -dc "$bundle/fastlewm.xz" > "$bin/fastlewm"
xz -dc "$bundle/wgpu-tests.xz" > "$bin/wgpu-tests"
chmod +x "$bin/fastlewm" "$bin/wgpu-tests"

# The Vulkan loader, where the machine lacks one (device README: unpack into /, then ldconfig).
if ! ldconfig -p | grep -q 'libvulkan\.so\.1'; then
  for f in "$bundle"/gl/*.deb; do dpkg -x "$f" / ; done
  ldconfig
  say "unpacked the Vulkan loader from $bundle/gl"
fi
# The NVIDIA driver's ICD where the loader does not find it by itself.
for icd in /usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json /usr/share/vulkan/icd.d/nvidia_icd.json /etc/vulkan/icd.d/nvidia_icd.json; do
  if [ -z "${VK_DRIVER_FILES:-}" ] && [ -f "$icd" ]; then export VK_DRIVER_FILES="$icd"; fi
done
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp}"
# The scripts and the Python the benchmarks use: this checkout, this machine's python3 (with
# CUDA when it has it).
export FASTLEWM_ROOT="$PWD" FASTLEWM_BIN="$bin/fastlewm"
export FASTLEWM_PYTHON="${FASTLEWM_PYTHON:-$(command -v python3)}"
torch_device=cpu
if "$FASTLEWM_PYTHON" -c 'import torch, sys; sys.exit(0 if torch.cuda.is_available() else 1)' 2>/dev/null; then
  torch_device=cuda
fi
failed=0
step() { # step NAME SECONDS CMD...: one measurement, its output in OUT/NAME.log, its time in the log
  local name=$1 limit=$2; shift 2
  local t0=$SECONDS
  timeout "$limit" "$@" > "$out/$name.log" 2>&1
  local rc=$?
  say "$name: exit $rc after $((SECONDS - t0)) s (limit $limit s)"
  if [ $rc -ne 0 ]; then failed=1; tail -5 "$out/$name.log" | sed 's/^/    /' | tee -a "$log"; fi
}

say "bundle of commit $(cat "$bundle/commit" 2>/dev/null || echo unknown); torch device $torch_device"
"$bin/fastlewm" --version | tee -a "$log"
"$bin/fastlewm" model-info --devices 2>&1 | tee -a "$log" "$out/model-info.json" > /dev/null
command -v nvidia-smi > /dev/null && nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader | tee -a "$log"

if [ $quick -eq 1 ]; then
  # lavapipe compiles every kernel with LLVM on first use: the test set takes ~10 minutes there.
  small=tiny paper=tiny train_batch=4 paper_batch=4 samples=32 iterations=3 tests_limit=1200 bench_limit=900
else
  small=small paper=paper train_batch=128 paper_batch=128 samples=300 iterations=30 tests_limit=90 bench_limit=130
fi
step wgpu-tests "$tests_limit" "$bin/wgpu-tests" --test-threads 1
step bench-train-small "$bench_limit" "$bin/fastlewm" bench train --preset "$small" --batch "$train_batch" --steps 3 --repeats 2 \
  --device wgpu --compare-torch --torch-device "$torch_device" --json "$out/bench-train-$small.json"
[ "$paper" != "$small" ] && step bench-train-paper "$bench_limit" "$bin/fastlewm" bench train --preset "$paper" --batch "$paper_batch" --steps 3 --repeats 2 \
  --device wgpu --compare-torch --torch-device "$torch_device" --json "$out/bench-train-$paper.json"
step bench-plan-paper "$bench_limit" "$bin/fastlewm" bench plan --preset "$paper" --engine burn --samples "$samples" \
  --iterations "$iterations" --repeats 3 --device wgpu --compare-torch --torch-device "$torch_device" \
  --json "$out/bench-plan-$paper.json"
for f in "$out"/bench-*.log; do
  echo "== $(basename "$f")"; grep -E '^\||target:|speed-up|device:|preset ' "$f"
done >> "$log"
say "done: $( [ $failed -eq 0 ] && echo 'every step passed' || echo 'a step FAILED' ); results in $out"
exit $failed
