//! gleam-sim: gleam's harness.
//!
//! # Layout
//!
//! * [`eval`]: ground-truth evaluation of the estimator on synthetic views.
//! * [`relaybench`]: relay latency and host cost on loopback.

pub mod eval;
pub mod relaybench;
