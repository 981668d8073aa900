//! Goal-conditioned planning with a latent world model: CEM, costs, MPC and LeWM's
//! evaluation protocol. Generic over [`PlanningModel`], so it compiles without the ML stack.

pub mod cem;
pub mod cost;
mod error;
pub mod eval;
pub mod exact;
mod model;
pub mod mpc;

pub use cem::{CemConfig, CemResult};
pub use error::PlanError;
pub use eval::{EvalConfig, EvalReport, evaluate, markdown_table};
pub use model::{PlanningModel, pick_outputs};
pub use mpc::{PlanTiming, Planner};
