#!/usr/bin/env bash
# wgnerf against the JAX reference (../shared/bench/nerf_ref.py), same config, same machine,
# one after the other: each trains a short and a long run on the same data, and the time
# per step is (long - short) / (steps difference), so start-up, data loading and kernel
# compilation cancel. Prints and writes OUT/compare.json with the throughput ratio
# wgnerf/reference (above 1: wgnerf trains faster).
#
#   bench/compare.sh [OUT_DIR]
#
# Environment: SHORT_STEPS (2), LONG_STEPS (6), BATCH (4096), SAMPLES (64), DATA (the
# NSVF Lego scene), REF (the reference script), PYTHON (a python with jax, numpy and pillow;
# default: bench/.venv, created and filled from PyPI if missing), WGNERF_TRAIN (the train
# binary; default target/release/train, built if missing), ADAPTER (wgnerf's adapter).
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
out=${1:-$root/bench/out/compare}
short=${SHORT_STEPS:-2}
long=${LONG_STEPS:-6}
batch=${BATCH:-4096}
samples=${SAMPLES:-64}
data=${DATA:-$root/../shared/data/lego/nsvf_100}
ref=${REF:-$root/../shared/bench/nerf_ref.py}
train=${WGNERF_TRAIN:-$root/target/release/train}
mkdir -p "$out"
: >"$out/log.txt"
export XDG_RUNTIME_DIR=${XDG_RUNTIME_DIR:-/tmp}

if [ -z "${PYTHON:-}" ]; then
  venv=$root/bench/.venv
  if ! "$venv/bin/python" -c 'import jax, numpy, PIL' 2>/dev/null; then
    echo "installing the reference's packages into $venv" >&2
    python3 -m venv "$venv"
    "$venv/bin/pip" install -q jax numpy pillow
  fi
  PYTHON=$venv/bin/python
fi
if [ ! -x "$train" ]; then
  (cd "$root" && cargo build --release --bin train)
fi
[ -f "$ref" ] || { echo "reference not found: $ref" >&2; exit 1; }
[ -d "$data" ] || { echo "data not found: $data" >&2; exit 1; }

# Seconds of wall time of one command (its output goes to the log).
seconds() {
  local t0 t1
  t0=$(date +%s.%N)
  "$@" >>"$out/log.txt" 2>&1
  t1=$(date +%s.%N)
  python3 -c "print($t1 - $t0)"
}
wg() {
  rm -rf "$out/wgnerf_$1"
  seconds "$train" --data "$data" --out "$out/wgnerf_$1" --steps "$1" --batch-rays "$batch" \
    --samples "$samples" --near 2 --far 6 --eval-every 0 --log-every "$1" --no-final-eval \
    ${ADAPTER:+--adapter "$ADAPTER"}
}
reference() {
  rm -rf "$out/ref_$1"
  seconds "$PYTHON" "$ref" --data "$data" --out "$out/ref_$1" --iters "$1" --batch "$batch" \
    --n_samples "$samples" --near 2 --far 6 --log_every "$1" --threads "$(nproc)"
}

echo "config: $batch rays x $samples samples, seed network; $short and $long steps" >&2
wg_short=$(wg "$short"); echo "wgnerf    $short steps: $wg_short s" >&2
ref_short=$(reference "$short"); echo "reference $short steps: $ref_short s" >&2
wg_long=$(wg "$long"); echo "wgnerf    $long steps: $wg_long s" >&2
ref_long=$(reference "$long"); echo "reference $long steps: $ref_long s" >&2

adapter=$(grep -m1 '^adapter: ' "$out/log.txt" | cut -c10- || true)
jax_devices=$(grep -m1 '"devices"' "$out/log.txt" | python3 -c 'import sys, json; print(json.loads(sys.stdin.read())["devices"])' 2>/dev/null || true)
python3 - "$out/compare.json" <<PY
import json, sys
steps = $long - $short
wg = ($wg_long - $wg_short) / steps
ref = ($ref_long - $ref_short) / steps
result = {
    "batch_rays": $batch, "samples": $samples, "short_steps": $short, "long_steps": $long,
    "wgnerf": {"adapter": "$adapter", "seconds": [$wg_short, $wg_long], "s_per_step": wg,
               "rays_per_s": $batch / wg},
    "reference": {"jax_devices": "$jax_devices", "seconds": [$ref_short, $ref_long],
                  "s_per_step": ref, "rays_per_s": $batch / ref},
    "throughput_ratio_wgnerf_over_reference": ref / wg,
}
json.dump(result, open(sys.argv[1], "w"), indent=2)
print(f"wgnerf    {wg:.3f} s/step ({$batch / wg:.0f} rays/s) on {result['wgnerf']['adapter']}")
print(f"reference {ref:.3f} s/step ({$batch / ref:.0f} rays/s) on {result['reference']['jax_devices']}")
print(f"throughput ratio wgnerf/reference: {ref / wg:.3f}")
PY
