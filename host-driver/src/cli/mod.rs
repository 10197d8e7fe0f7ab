//! One module per `precut` subcommand: parse the arguments, call one library function, return
//! or print the JSON.
//!
//! Layer: the top; may import every room. No room imports `cli`.

pub mod bench;
pub mod camera;
pub mod campaign;
pub mod check_config;
pub mod clearance;
pub mod emulate_ur;
pub mod kinematics;
pub mod laws;
pub mod perceive;
pub mod record;
pub mod replay;
pub mod run;
pub mod sim;
pub mod ur_check;
pub mod verify;

pub use crate::error::BadInput;

/// Prints `v` as pretty JSON on stdout. A closed pipe (`precut … | head`) ends the output
/// quietly instead of panicking the way `println!` does.
pub fn print_json<T: serde::Serialize>(v: &T) -> anyhow::Result<()> {
    use std::io::Write;
    let text = serde_json::to_string_pretty(v)?;
    let mut out = std::io::stdout().lock();
    match writeln!(out, "{text}").and_then(|()| out.flush()) {
        Err(e) if e.kind() == std::io::ErrorKind::BrokenPipe => Ok(()),
        r => Ok(r?),
    }
}
