//! gleam-sim: gleam's harness.
//!
//! # Layout
//!
//! * [`classroom`]: one host and N peers in one process over real QUIC; per-peer error, latency, adaptation.
//! * [`eval`]: ground-truth evaluation of the estimator on synthetic views.
//! * [`report`]: error against run time over policies, viewpoints, composers and lighting.
//! * [`scenebench`]: scene-driven plans against the full pipeline: time and the error that matters.
//! * [`relaybench`]: relay latency and host cost on loopback.

pub mod classroom;
pub mod eval;
pub mod relaybench;
pub mod report;
pub mod scenebench;
