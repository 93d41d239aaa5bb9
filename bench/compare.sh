#!/usr/bin/env bash
# wgnerf against the JAX reference (../shared/bench/nerf_ref.py) on the same machine, one
# after the other, in two parts. Prints both and writes OUT/compare.json.
#
# 1. Throughput at the reference's config (the seed model): each trains a short and a long
#    run on the same data, and the time per step is (long - short) / (steps difference), so
#    start-up, data loading and kernel compilation cancel; the ratio wgnerf/reference is
#    above 1 where wgnerf trains faster.
# 2. Time to the reference's PSNR: the reference trains REF_STEPS steps and is scored on the
#    val views; that PSNR is the bar. wgnerf's ngp model (its defaults) and seed model (the
#    reference's config) then train in segments (`--resume` with more `--steps`, each
#    segment's end scored on the same val views) until they reach it. A time is seconds of
#    training as each tool counts them: start-up, compilation and evaluation excluded. The
#    segments bound when a model got there: after the last segment below the bar, by the
#    first at or above it.
#
#   bench/compare.sh [OUT_DIR]
#
# Environment: SHORT_STEPS (2), LONG_STEPS (6), BATCH (4096), SAMPLES (64), DATA (the
# NSVF Lego scene), REF (the reference script), PYTHON (a python with jax, numpy and pillow;
# default: bench/.venv, created and filled from PyPI if missing), WGNERF_TRAIN (the train
# binary; default target/release/train, built if missing), ADAPTER (wgnerf's adapter);
# THROUGHPUT (1; 0 skips part 1, keeping an earlier run's figures in OUT); part 2: TO_PSNR
# (1; 0 skips it), REF_STEPS (50; at 200 the seed model trains for hours on a CPU),
# NGP_STEPS (the ngp segments' ends: "16 32 64 128 256 512 1024 2048"), SEED_STEPS (the
# seed's segment ends; default 3/4, 1, 5/4, 3/2 and 2 times REF_STEPS).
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
[ "${THROUGHPUT:-1}" = 0 ] || : >"$out/log.txt"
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
  seconds "$train" --model seed --data "$data" --out "$out/wgnerf_$1" --steps "$1" --batch-rays "$batch" \
    --samples "$samples" --near 2 --far 6 --eval-every 0 --log-every "$1" --no-final-eval \
    ${ADAPTER:+--adapter "$ADAPTER"}
}
reference() {
  rm -rf "$out/ref_$1"
  seconds "$PYTHON" "$ref" --data "$data" --out "$out/ref_$1" --iters "$1" --batch "$batch" \
    --n_samples "$samples" --near 2 --far 6 --log_every "$1" --threads "$(nproc)"
}

if [ "${THROUGHPUT:-1}" = 1 ]; then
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
fi

[ "${TO_PSNR:-1}" = 1 ] || exit 0

# Part 2: time to the reference's PSNR.
ref_steps=${REF_STEPS:-50}
ngp_steps=${NGP_STEPS:-16 32 64 128 256 512 1024 2048}
seed_steps=${SEED_STEPS:-$(python3 -c "r = $ref_steps; print(*sorted({round(r * f) for f in (0.75, 1, 1.25, 1.5, 2)}))")}
field() { python3 -c "import json, sys; print(json.load(open(sys.argv[1]))[sys.argv[2]])" "$@"; }

rm -rf "$out/ref_psnr"
"$PYTHON" "$ref" --data "$data" --heldout "$data" --out "$out/ref_psnr" --iters "$ref_steps" \
  --batch "$batch" --n_samples "$samples" --near 2 --far 6 --log_every 50 \
  --eval_at "$ref_steps" --threads "$(nproc)" >>"$out/log.txt" 2>&1
read -r bar ref_seconds < <(python3 - "$out/ref_psnr/log.jsonl" <<'PY'
import json, sys
events = [json.loads(line) for line in open(sys.argv[1])]
ev = [e for e in events if e["event"] == "eval"][-1]
tr = [e for e in events if e["event"] == "train" and e["iter"] == ev["iter"]][-1]
print(ev["psnr_mean_of_views"], tr["train_wall_s"])
PY
)
echo "reference $ref_steps steps: $bar dB in $ref_seconds s of training" >&2

# Trains run folder $1 (flags $3...) through the segment ends $2 until its val PSNR reaches
# the bar; prints one JSON object with every segment's step, seconds and PSNR.
segments() {
  local dir=$1 ends=$2 first=1 end psnr
  shift 2
  rm -rf "$dir"
  local rows=()
  for end in $ends; do
    if [ $first = 1 ]; then
      "$train" --data "$data" --out "$dir" --steps "$end" --eval-every 0 "$@" \
        ${ADAPTER:+--adapter "$ADAPTER"} >>"$out/log.txt" 2>&1
      first=0
    else
      "$train" --data "$data" --out "$dir" --resume --steps "$end" --eval-every 0 \
        ${ADAPTER:+--adapter "$ADAPTER"} >>"$out/log.txt" 2>&1
    fi
    psnr=$(field "$dir/summary.json" val_psnr)
    rows+=("{\"step\": $end, \"seconds\": $(field "$dir/summary.json" seconds), \"val_psnr\": $psnr}")
    echo "  $(basename "$dir") step $end: $psnr dB" >&2
    if python3 -c "import sys; sys.exit(not $psnr >= $bar)"; then break; fi
  done
  (IFS=,; echo "[${rows[*]}]")
}

# Mesa compiles a pipeline at its first dispatch and caches it on disk: a first short ngp run
# keeps that out of the timed segments (the seed's pipelines are cached by part 1).
rm -rf "$out/ngp_warmup"
"$train" --data "$data" --out "$out/ngp_warmup" --steps 2 --eval-every 0 --no-final-eval \
  ${ADAPTER:+--adapter "$ADAPTER"} >>"$out/log.txt" 2>&1
ngp_rows=$(segments "$out/ngp_psnr" "$ngp_steps")
seed_rows=$(segments "$out/seed_psnr" "$seed_steps" --model seed --batch-rays "$batch" \
  --samples "$samples" --near 2 --far 6)

python3 - "$out/compare.json" <<PY
import json, sys
import os
# Part 1's figures, where this run or an earlier one (THROUGHPUT=0) wrote them.
result = json.load(open(sys.argv[1])) if os.path.exists(sys.argv[1]) else {}
bar = $bar
def reached(rows):
    hit = next((r for r in rows if r["val_psnr"] >= bar), None)
    below = [r for r in rows if r["val_psnr"] < bar]
    return {"segments": rows, "reached": hit is not None,
            "seconds_at_most": hit and hit["seconds"],
            "seconds_more_than": below[-1]["seconds"] if below else 0.0}
result["time_to_reference_psnr"] = {
    "reference": {"steps": $ref_steps, "val_psnr": bar, "seconds": $ref_seconds},
    "wgnerf_ngp": reached($ngp_rows),
    "wgnerf_seed": reached($seed_rows),
}
json.dump(result, open(sys.argv[1], "w"), indent=2)
print(f"time to the reference's {bar:.2f} dB (its {$ref_steps} steps), seconds of training:")
print(f"  reference    {$ref_seconds:.1f}")
for name in ("wgnerf_ngp", "wgnerf_seed"):
    r = result["time_to_reference_psnr"][name]
    if r["reached"]:
        print(f"  {name:12} {r['seconds_more_than']:.1f} to {r['seconds_at_most']:.1f}")
    else:
        last = r["segments"][-1]
        print(f"  {name:12} not reached: {last['val_psnr']:.2f} dB after {last['seconds']:.1f}")
PY
