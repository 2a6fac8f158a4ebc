# The two commands the README promises. Both work on a fresh machine with the Rust toolchain.
.PHONY: demo test bench

# Main job (until the runtime lands, issue #3): sample the default 3-clip layout, simulate a
# scripted grasp-and-lift, and write the four camera views before and after to out/snapshot/.
demo:
	cargo run -p tether-sim --release --example snapshot -- --seed 3 --out out/snapshot

# Every test of the workspace (unit, integration, doc).
test:
	cargo test --workspace

bench:
	cargo bench -p tether-sim --bench sim
