//! selectfusion: learned selective sensor fusion (SelectFusion, Chen et al., IEEE TNNLS 2022)
//! made visible and measurable. This crate holds all logic; the binary (`main.rs`, `cli/`) parses
//! arguments and renders progress.
//!
//! Data flows one way: [`data`] (sequences: real formats and synthetic worlds) -> [`degrade`] ->
//! [`model`] -> [`analysis`] -> sinks ([`record`], [`app`]), driven by the run loop in
//! [`pipeline`]. `docs/architecture.md` has the module map.

pub mod allocator;
pub mod analysis;
pub mod app;
pub mod atomic_file;
pub mod data;
pub mod degrade;
pub mod device;
pub mod eval;
pub mod geometry;
pub mod model;
pub mod pipeline;
pub mod record;
pub mod rng;
pub mod sensors;
pub mod shipped;
pub mod study;
pub mod threads;
pub mod train;
