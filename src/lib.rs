//! selectfusion: learned selective sensor fusion (SelectFusion, Chen et al., IEEE TNNLS 2022)
//! made visible and measurable. This crate holds all logic; `main.rs` is a thin CLI.
//!
//! Data flows one way: [`data`] (sequences: real formats and synthetic worlds) -> degrade ->
//! model -> analysis -> sinks. See `README.md` for which parts exist today.

pub mod analysis;
pub mod app;
pub mod data;
pub mod degrade;
pub mod eval;
pub mod geometry;
pub mod model;
pub mod pipeline;
pub mod record;
pub mod rng;
pub mod sensors;
pub mod study;
pub mod train;
