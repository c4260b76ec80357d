//! gleam-sim: gleam's harness.
//!
//! # Layout
//!
//! * [`eval`]: ground-truth evaluation of the estimator on synthetic views.

pub mod eval;
