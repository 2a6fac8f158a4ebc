//! End-to-end tests: the real `tether` binary and real plugin libraries, built here.

mod common;
mod datasets;
mod episodes;
mod franka;
mod learned;
mod plugins;
mod record;
mod scripted;
mod selector;
