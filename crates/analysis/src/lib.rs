//! The paper's analyses (docs/model.md §6) over any [`fastlewm_infer::PlanningModel`]: open-loop
//! latent error curves with least-squares slopes, linear / MLP probes of the frozen encoder, and
//! the figures: charts drawn with plotters in an embedded font (crate::style), training loss and
//! learning curves, and episode GIFs.

pub mod axis;
pub mod canvas;
pub mod fit;
pub mod learning_curve;
pub mod loss_curve;
pub mod marks;
pub mod openloop;
pub mod plot;
pub mod probe;
pub mod style;
pub mod tradeoff;
pub mod video;

pub use fit::{LineFit, fit_line};
pub use learning_curve::{LearningPoint, LearningSeries, Reference, write_learning_curve};
pub use loss_curve::write_loss_curve;
pub use openloop::{Curve, OpenLoopConfig, Rollout, open_loop, rollout, start_rows, to_csv};
pub use plot::write_chart;
pub use video::EpisodeVideo;
