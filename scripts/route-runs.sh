#!/usr/bin/env bash
# Trains and evaluates route models one after another, the protocol of the README's Tables II
# and III: each NAME=FLAGS argument trains
#   python -m tether_train route --data DATA --out out/runs/NAME --config cpu --threads 2 FLAGS
# then runs `tether eval --single-clip --primitives route --trials 5 --seed E` at E = 0 and 1,
# and appends one line per step to out/runs/results.txt. One run at a time: on two cores a
# second run (or a build) beside it slows both several times over. `touch out/runs/stop` ends
# the queue before its next run. Runs are checkpointed: the same command again (after a kill or
# in a new session) skips what is done and continues a run from its last checkpoint, with the
# weights an uninterrupted run would have had.
#
#   scripts/route-runs.sh "noaug_s0=--seed 0 --no-augment" "side_s0=--seed 0 --side-camera"
#
# DATA defaults to data/route (`tether collect route --episodes 1400 --seed 0 --out data/route`).
set -uo pipefail
cd "$(dirname "$0")/.."
data="${DATA:-data/route}"
[ -f "$data/meta/info.json" ] || { echo "$data: no dataset; collect it first (see above)" >&2; exit 1; }
[ -x target/release/tether ] || { echo "build first: cargo build --release --workspace" >&2; exit 1; }
mkdir -p out/runs out/eval
log=out/runs/results.txt
for job in "$@"; do
  [ -e out/runs/stop ] && { echo "$(date -u +%FT%TZ) stopped before ${job%%=*}" >> "$log"; exit 0; }
  name="${job%%=*}"; flags="${job#*=}"
  [ "$name" != "$job" ] || { echo "$job: expected NAME=FLAGS" >&2; exit 2; }
  if [ -f "out/runs/$name/route_head.onnx" ] && [ ! -f "out/runs/$name/checkpoint.pt" ]; then
    echo "$(date -u +%FT%TZ) $name trained already" >> "$log"
  else
    start=$(date +%s)
    # shellcheck disable=SC2086 # FLAGS are words for the trainer
    (cd training && python3 -m tether_train route --data "../$data" --out "../out/runs/$name" \
        --config cpu --threads 2 --resume $flags) >> "out/runs/$name.train.log" 2>&1
    rc=$?
    r2=$(grep -o "R^2 per dim.*" "out/runs/$name.train.log" | tail -1)
    echo "$(date -u +%FT%TZ) $name [$flags] train rc=$rc $(( ($(date +%s) - start) / 60 )) min; last $r2" >> "$log"
    [ $rc -eq 0 ] || continue
  fi
  for e in 0 1; do
    if grep -qE '^route' "out/runs/${name}_e$e.log" 2>/dev/null; then
      continue
    fi
    ./target/release/tether eval --single-clip --primitives route --trials 5 --seed "$e" \
      --models "out/runs/$name" --out "out/eval/${name}_e$e" > "out/runs/${name}_e$e.log" 2>&1
    echo "$(date -u +%FT%TZ) $name eval seed $e rc=$? $(grep -E '^route' "out/runs/${name}_e$e.log" | tr -s ' ' | tr '\n' ' ')" >> "$log"
  done
done
