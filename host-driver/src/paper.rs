//! The paper's controller configuration (`fixtures/config/paper.json`), built into the binary
//! once: the default of every command that takes `--config`.
//!
//! Layer: may import nothing of this crate (every room may use it).

/// The paper's configuration: the controller's default parameters (JSON).
pub const CONFIG: &str = include_str!("../../fixtures/config/paper.json");
