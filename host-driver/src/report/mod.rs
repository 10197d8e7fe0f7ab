//! What a simulated run leaves behind: `trace.csv` (one row per control cycle),
//! `summary.json`, and the paper's figures as PNGs (`plotters`, with a font shipped in the
//! repository so that text renders on a machine without system fonts).
//!
//! Layer: may import only the bottom rooms (`error`, `paper`, `progress`): the simulator and the
//! loop fill its types, and Fig. 10 draws any [`figures::DepthPicture`].

pub mod figures;
pub mod summary;
pub mod trace;
