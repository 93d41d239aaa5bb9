#!/usr/bin/env bash
# CI on an emulated slow lavapipe host: `.ci/run` on a fresh clone of HEAD with lavapipe's
# shaders unoptimised (GALLIVM_PERF=nopt), one rasterizer thread and 128-bit vectors, and the
# yardstick of `bench --kernels-only` under the same settings before and after. On the
# 2-core Intel hosts (yardstick 4-9 GFLOP/s) this reads 0.43-0.67 GFLOP/s, about the AMD
# family-23 hosts' 0.42. Not the same profile (there, loads are slow and arithmetic is not;
# here, everything the rasterizer runs is slow), and the build runs at this CPU's speed.
# Usage: bench/slow_host.sh [WORK_DIR]   (default: a new temporary folder; logs land there)
set -euo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)
work=${1:-$(mktemp -d)}
mkdir -p "$work"
work=$(cd "$work" && pwd)   # absolute: the script works in the clone below it
rm -rf "$work/clone"
git clone -q "$repo" "$work/clone"
cd "$work/clone"
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-/tmp}"
cargo build --release -q --bin bench
yardstick() {
  GALLIVM_PERF=nopt LP_NUM_THREADS=1 LP_NATIVE_VECTOR_WIDTH=128 ./target/release/bench --kernels-only 2>&1 \
    | grep 'yardstick matmul:'
}
before=$(yardstick)
echo "before: $before"
start=$(date +%s)
status=0
GALLIVM_PERF=nopt LP_NUM_THREADS=1 LP_NATIVE_VECTOR_WIDTH=128 ./.ci/run > "$work/ci.log" 2>&1 || status=$?
echo ".ci/run: exit $status in $(( $(date +%s) - start )) s (log: $work/ci.log)"
after=$(yardstick)
echo "after: $after"
results=$(grep -c '^test result' "$work/ci.log" || true)
failed=$(grep '^test result' "$work/ci.log" | grep -vc ' 0 failed;' || true)
echo "test result lines: $results, with failures: $failed"
exit "$status"
