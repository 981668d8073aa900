//! The inference interface at the bottom of the planning stack: what a planner, an analysis
//! or a benchmark needs from a world model. burn's `WorldModel` (crates/model) and the fused
//! CPU engine (crates/engine) both implement [`PlanningModel`]; the planners (crates/plan)
//! depend only on this crate, so they compile without the ML stack.

mod error;
mod model;

pub use error::InferError;
pub use model::{PlanningModel, pick_outputs};
