//! Progress bars on stderr for the commands that run longer than a few seconds (`precut sim`,
//! `precut record`, `precut verify`, `precut campaign run`), drawn with `indicatif` only when
//! stderr is a terminal. Piped or logged stderr gets nothing from here (indicatif's hidden draw
//! target), so CI logs and scripts read the same bytes with or without a bar.
//!
//! Layer: may import std and `indicatif` only (every room may use it).

use std::io::IsTerminal;

pub use indicatif::ProgressBar;
use indicatif::{ProgressDrawTarget, ProgressStyle};

/// Whether bars are drawn: stderr is a terminal.
pub fn on_terminal() -> bool {
    std::io::stderr().is_terminal()
}

/// A bar of `len` steps in `template` (indicatif's template syntax), drawn on stderr when
/// `draw` is true and hidden (nothing written, ever) otherwise.
pub fn bar(len: u64, template: &str, draw: bool) -> ProgressBar {
    let target = if draw {
        ProgressDrawTarget::stderr()
    } else {
        ProgressDrawTarget::hidden()
    };
    // The templates are this crate's constants; a bad one falls back to indicatif's plain bar.
    let style = ProgressStyle::with_template(template)
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("#>-");
    ProgressBar::with_draw_target(Some(len), target).with_style(style)
}

/// The bar of one simulated run (`precut sim`, `precut record`): percent of the simulated
/// duration, on a terminal only (`None` otherwise: the simulator then does not even report).
pub fn sim_bar(command: &str) -> Option<ProgressBar> {
    if !on_terminal() {
        return None;
    }
    let pb = bar(100, "{prefix} [{bar:40}] {pos:>3}% {elapsed}", true);
    pb.set_prefix(command.to_string());
    Some(pb)
}

/// The simulator's progress callback (`sim::runner::Options::progress`, the share of the
/// simulated duration done, 0..=1) that moves `pb`.
pub fn share_callback(pb: &ProgressBar) -> Box<dyn FnMut(f64) + Send> {
    let pb = pb.clone();
    Box::new(move |x: f64| pb.set_position((x.clamp(0.0, 1.0) * 100.0).round() as u64))
}
