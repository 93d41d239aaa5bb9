#!/usr/bin/env bash
# Held-out PSNR of two train binaries side by side: each scene is trained by BEFORE, then by
# AFTER, with the defaults and --max-seconds (540: the runs the README quotes), one run at a
# time; the yardstick (`bench --kernels-only`) is read before each pair, as the host's speed
# drifts. Prints a table and writes OUT/before_after.json.
#
#   bench/before_after.sh BEFORE_TRAIN AFTER_TRAIN [OUT_DIR]
#
# Environment: SECONDS_BUDGET (540), SCENES ("builtin lego": the built-in scene and
# ../shared/data/lego/nsvf_100), ORDER ("before after"; "after before" runs the new binary
# first, against drift), BENCH (the bench binary for the yardstick; default
# target/release/bench).
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
before=$1
after=$2
out=${3:-$root/bench/out/before_after}
budget=${SECONDS_BUDGET:-540}
bench=${BENCH:-$root/target/release/bench}
mkdir -p "$out"
export XDG_RUNTIME_DIR=${XDG_RUNTIME_DIR:-/tmp}
rows=()
for scene in ${SCENES:-builtin lego}; do
  data=()
  [ "$scene" = lego ] && data=(--data "$root/../shared/data/lego/nsvf_100")
  yard=$("$bench" --kernels-only 2>&1 | sed -n 's/.*yardstick matmul [^:]*: *\([0-9.]*\) GFLOP\/s.*/\1/p' | head -n 1)
  for which in ${ORDER:-before after}; do
    bin=$before
    [ "$which" = after ] && bin=$after
    dir=$out/${scene}_$which
    rm -rf "$dir"
    t0=$(date +%s.%N)
    "$bin" "${data[@]}" --out "$dir" --max-seconds "$budget" > "$dir.log" 2>&1
    t1=$(date +%s.%N)
    row=$(python3 - "$dir/summary.json" "$scene" "$which" "$yard" "$t0" "$t1" <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))
print(json.dumps({"scene": sys.argv[2], "binary": sys.argv[3], "yardstick_gflops": float(sys.argv[4] or "nan"),
                  "val_psnr": s["val_psnr"], "step": s["step"], "seconds": s["seconds"],
                  "process_seconds": float(sys.argv[6]) - float(sys.argv[5]), "eval_scale": s.get("eval_scale")}))
PY
)
    echo "$row"
    rows+=("$row")
  done
done
printf '%s\n' "${rows[@]}" | python3 <(cat <<'PY'
import json, sys
rows = [json.loads(l) for l in sys.stdin]
json.dump(rows, open(sys.argv[1], "w"), indent=1)
print("| scene | binary | yardstick GFLOP/s | held-out PSNR dB | steps | s of training | s of process |")
print("|---|---|---|---|---|---|---|")
for r in rows:
    print("| {scene} | {binary} | {yardstick_gflops} | {val_psnr:.2f} | {step} | {seconds:.1f} | {process_seconds:.1f} |".format(**r))
PY
) "$out/before_after.json"
