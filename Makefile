# The two commands the README promises. Both work on a fresh Debian machine with Rust.
.PHONY: demo test bench deps

# Installs OpenCV and clang if missing (idempotent).
deps:
	./scripts/install-deps.sh

# Main job: the learned hierarchy (the selector head of models/selector over the learned route)
# against the paper's state machine (with the same learned route) on the default 3-clip layout
# in the simulator, 10 seeded trials each; prints the success table (records in out/demo/) and
# draws the learned hierarchy's first episode, every decision labelled (out/demo/episode.png).
demo: deps
	cargo build --release --workspace
	./target/release/tether eval configs/tasks/three_clips_a.toml --selectors learned,state_machine --models models/selector --trials 10 --seed 0 --out out/demo
	./target/release/tether render configs/tasks/three_clips_a.toml --seed 0 --selector learned --models models/selector --strip out/demo/episode.png --out out/demo/frames

# Every test: the workspace's (unit, integration, doc; the end-to-end tests run the real
# `tether` binary, which loads the plugins built next to it, so build them first), the test
# plugins' own unit tests (skill_api::testing), and the training package's (tiny data, seconds).
test: deps
	cargo build --workspace
	cargo test --workspace
	cargo test --manifest-path tests/plugins/Cargo.toml --target-dir target/test-plugins
	cd training && python3 -m pytest -q tests

bench:
	cargo bench -p tether-sim --bench sim
	cargo bench -p tether-cable --bench scheduler
	cargo build --release --workspace
	./target/release/tether bench --models models/route
	if [ -d models/selector ]; then ./target/release/tether bench --models models/selector --selectors learned,state_machine; fi
