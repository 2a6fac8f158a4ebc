#!/usr/bin/env bash
# Renders the picture set of docs/pictures.md: the four cameras at the start of two episodes of
# the default task, each with its own randomised look, and one with the nominal look.
# Run from the repository root after `cargo build --release --workspace`.
set -euo pipefail
bin=target/release/tether
task=configs/tasks/three_clips_a.toml
for seed in 0 1; do
    "$bin" render "$task" --seed "$seed" --out "docs/pictures/seed$seed" >/dev/null
done
nominal=$(mktemp --suffix=.toml)
trap 'rm -f "$nominal"' EXIT
cat "$task" > "$nominal"
printf '\n[appearance]\nrandomise = false\n' >> "$nominal"
"$bin" render "$nominal" --seed 0 --out docs/pictures/nominal >/dev/null
echo "wrote docs/pictures/{seed0,seed1,nominal}"
