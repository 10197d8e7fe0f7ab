//! precut-host: the adapters around `precut-core` (files, sockets, clocks, CLI). No law lives here.
//!
//! - [`camera`]: point clouds in (PLY files, the lab mockup fixture generator).
//! - [`cli`]: one module per `precut` subcommand.
//! - [`faultnet`]: a fault-injecting proxy between `precut run --sim` and the emulated arms.

pub mod bench;
pub mod camera;
pub mod campaign;
pub mod cli;
pub mod faultnet;
pub mod foxglove;
pub mod golden;
pub mod report;
pub mod rt;
pub mod sim;
pub mod ur;
