//! The paper's analyses (docs/model.md §6) over any [`fastlewm_infer::PlanningModel`]: open-loop
//! latent error curves with least-squares slopes, their charts, and linear / MLP probes of
//! the frozen encoder.

pub mod canvas;
pub mod fit;
pub mod openloop;
pub mod plot;
pub mod probe;
pub mod tradeoff;

pub use fit::{LineFit, fit_line};
pub use openloop::{Curve, OpenLoopConfig, Rollout, open_loop, rollout, start_rows, to_csv};
pub use plot::write_chart;
