//! fastlewm-model: the JEPA world models of docs/model.md §2 on burn.
//!
//! Reading order: `config` (sizes and presets) -> `layers` (attention, MLP, blocks) ->
//! `encoder` + `projector` (pixels -> latent) -> `action` (action blocks -> tokens) -> `lewm`
//! (autoregressive baseline) -> `fast_lewm` (action-prefix encoder + pointwise predictor, as the authors' release builds them) ->
//! `sigreg` (anti-collapse regulariser) -> `world_model` (the interface trainers and planners
//! use) -> `planning` (burn's forward behind `fastlewm_infer::PlanningModel`) -> `params`
//! (parameter counting and gradient walks).

pub mod action;
mod calibrate;
pub mod config;
pub mod device;
pub mod encoder;
pub mod error;
pub mod fast_lewm;
pub mod layers;
pub mod lewm;
pub mod params;
pub mod planning;
pub mod projector;
pub mod sigreg;
pub mod world_model;

#[cfg(test)]
mod world_model_tests;

pub use config::{ADALN_EPS, ModelConfig, ModelKind, NORM_EPS, PRESETS, Variant};
pub use device::{Adapter, ComputeDevice, DeviceChoice};
pub use encoder::frames_tensor;
pub use error::ModelError;
pub use params::ParameterCounts;
pub use planning::BurnPlanning;
pub use world_model::{Dynamics, LossOutput, WorldModel};
