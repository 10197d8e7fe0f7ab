//! The per-cycle verification tools of the controller (issue 6): the WCET benchmark behind
//! `precut bench`, and the pieces the verification tests share (synthetic scenes, the painted
//! stack probe).
//!
//! Layer: may import `camera` and the bottom rooms (`error`, `paper`, `progress`); nothing above
//! (only `cli` calls it).

pub mod callgrind;
pub mod pin;
pub mod run;
pub mod stack;
pub mod stats;
pub mod synth;
