//! The robustness campaign (issue 10): scenes × seeds × perturbations, run on this machine (a
//! thread pool, or Slurm array shards) or on a Ray cluster (`tools/campaign_ray.py`), with one
//! result file per task and a report of success rates with Wilson intervals.
//!
//! Layer: may import `sim`, `report` and the bottom rooms (`error`, `paper`, `progress`); nothing
//! above (only `cli` calls it).
//!
//! * [`plan`]: the task list, a pure function of the perturbation file, scenes and seeds;
//!   the factor table over [`Perturbation`] (`sim::perturb`), which is what the simulator takes;
//! * [`run`]: the executor (thread pool of child processes, atomic result files, resume,
//!   shards) and the `run-task` result format;
//! * [`report`]: `report.json`, `report.md` and the plots.

pub mod plan;
pub mod report;
pub mod run;

pub use plan::{Perturbation, Task};
pub use run::{Ran, TaskResult, TaskRunner};
