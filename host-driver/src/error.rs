//! The error of bad input that every room may raise, and the exit codes the binary maps a
//! command's error to.
//!
//! May import: std and external crates only (the bottom of the layers: every room may use it).

/// An error in the user's input (a file, an argument, a configuration): the binary exits with
/// [`EXIT_BAD_INPUT`].
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct BadInput(pub String);

/// Exit code of bad input: the message names what is wrong; nothing is written on stdout.
pub const EXIT_BAD_INPUT: u8 = 2;

/// Exit code of any other error that ended a command (I/O, a peer that went away).
pub const EXIT_FAILURE: u8 = 1;

/// The exit code of an error that ended a command: [`EXIT_BAD_INPUT`] when the error is (or
/// wraps, through `anyhow` context) a [`BadInput`], [`EXIT_FAILURE`] otherwise.
pub fn exit_code(e: &anyhow::Error) -> u8 {
    if e.downcast_ref::<BadInput>().is_some() {
        EXIT_BAD_INPUT
    } else {
        EXIT_FAILURE
    }
}
