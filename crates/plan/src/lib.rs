//! Goal-conditioned planning with a latent world model: the planner seam ([`Optimiser`]: CEM
//! the default, iCEM, MPPI), costs, MPC and LeWM's evaluation protocol with its statistics
//! (Wilson intervals, the paired McNemar test; [`stats`]). Generic over
//! [`fastlewm_infer::PlanningModel`], so it compiles without the ML stack.

pub mod cem;
pub mod cost;
mod error;
pub mod eval;
pub mod grad;
pub mod icem;
pub mod mpc;
pub mod mppi;
pub mod optimiser;
pub mod shard;
pub mod stats;
#[cfg(test)]
mod testing;

pub use cem::CemConfig;
pub use error::PlanError;
pub use eval::{EvalConfig, EvalReport, Filming, evaluate, markdown_table, mcnemar};
pub use grad::GradConfig;
pub use icem::IcemConfig;
pub use mpc::{PlanTiming, Planner};
pub use mppi::MppiConfig;
pub use optimiser::{Cost, Optimiser, Problem, Solution};
pub use shard::{Shard, merge};
pub use stats::{Interval, McNemar, wilson, wilson95};
