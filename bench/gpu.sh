#!/usr/bin/env bash
# For a machine with a real GPU and no network: runs wgnerf from binaries built beforehand on
# a normal machine and installs nothing. Build them first, from the repository root:
#
#   cargo build --release --bins && cargo test --release --workspace --no-run
#
# then carry target/release/{train,render,bench,view} and target/release/deps/ (the test
# executables) along with the working tree, and run
#
#   bench/gpu.sh OUT_DIR
#
# It lists the adapters, runs the GPU test executables on the default (best) adapter, runs
# the benchmark of the ngp model, of the seed's configuration and at width 64, and the side-by-side comparison
# with the JAX reference (on the GPU when the machine's JAX sees CUDA; skipped without JAX).
# Logs and JSON go to OUT_DIR. Each part has a time limit, and all of them together a deadline
# of 9 minutes, so the whole stays under 10.
set -uo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
out=${1:?usage: bench/gpu.sh OUT_DIR}
mkdir -p "$out"
rel=$root/target/release
export XDG_RUNTIME_DIR=${XDG_RUNTIME_DIR:-/tmp}
summary=$out/summary.txt
: >"$summary"
note() { echo "$*" | tee -a "$summary"; }
deadline=$(($(date +%s) + 540))
# Seconds a part may run: its own limit, or what is left before the deadline if less.
limit() {
  local left=$((deadline - $(date +%s)))
  echo $(($1 < left ? $1 : (left > 1 ? left : 1)))
}

if ! ldconfig -p 2>/dev/null | grep 'libvulkan\.so\.1' >/dev/null; then
  note "no Vulkan loader (libvulkan.so.1) found: unpack Debian's libvulkan1 there first, or no adapter will show up"
fi
for b in train render bench; do
  [ -x "$rel/$b" ] || { note "missing $rel/$b: build it first (see the top of this script)"; exit 1; }
done

note "== adapters"
"$rel/train" --list-adapters 2>&1 | tee "$out/adapters.txt" | tee -a "$summary"

note "== tests"
fails=0
# (`shaders` and `pictures` need no GPU, and `shaders` reads shaders/ at the build machine's path.)
for name in kernels training training_ngp end_to_end datasets checkpoints; do
  exe=$(ls -t "$rel"/deps/"$name"-* 2>/dev/null | grep -v '\.d$' | head -n 1 || true)
  if [ -z "$exe" ]; then note "$name: no test executable (run cargo test --release --no-run)"; continue; fi
  if timeout "$(limit 240)" "$exe" --test-threads 1 >"$out/test_$name.txt" 2>&1; then
    note "$name: $(grep -E '^test result' "$out/test_$name.txt" | tail -n 1)"
  else
    fails=$((fails + 1))
    note "$name: FAILED (see test_$name.txt)"
  fi
done

# One benchmark run under a time limit; its table goes to the summary, or why there is none.
bench() {
  local name=$1 limit
  limit=$(limit "$2")
  shift 2
  note "== benchmark, $name"
  timeout "$limit" "$rel/bench" --json "$out/bench_$name.json" "$@" >"$out/bench_$name.txt" 2>&1
  local rc=$?
  cat "$out/bench_$name.txt" >>"$summary"
  [ $rc -eq 0 ] || note "bench $name: exit $rc$([ $rc -eq 124 ] && echo ", stopped after $limit s")"
}
# The ngp model at instant-ngp's 2^18 samples a step (its samples/s per pass), then the seed
# network and the same at width 64, both at 4096 rays x 64 samples.
bench ngp 120 --model ngp --samples-per-step 262144 --reps 5
bench seed 120 --reps 5
bench width64 60 --hidden 64 --reps 5

note "== viewer frame times (800x800, the built-in scene)"
if command -v xvfb-run >/dev/null 2>&1 && [ -x "$rel/view" ]; then
  timeout "$(limit 90)" "$rel/train" --out "$out/view_run" --overwrite --no-final-eval >"$out/view_train.txt" 2>&1
  # Each resolution level's time, from its first band to its last.
  timeout "$(limit 60)" xvfb-run -a -s "-screen 0 1024x900x24" "$rel/view" --checkpoint "$out/view_run" \
    --size 800x800 --timings --screenshot "$out/view_800.png" >"$out/view.txt" 2>&1
  grep -E '^level' "$out/view.txt" | tee -a "$summary" || note "view: no timings (see view.txt)"
else
  note "no xvfb-run or view binary: viewer frame times skipped"
fi

note "== side by side with the reference"
if python3 -c 'import jax, numpy, PIL' 2>/dev/null; then
  PYTHON=python3 WGNERF_TRAIN=$rel/train SHORT_STEPS=${SHORT_STEPS:-10} LONG_STEPS=${LONG_STEPS:-60} \
    timeout "$(limit 200)" "$root/bench/compare.sh" "$out/compare" 2>&1 | tee -a "$summary"
else
  note "python3 has no jax: comparison skipped"
fi
note "== done ($fails test executables failed)"
