//! fastlewm-engine: a fused, allocation-light fp32 CPU forward of trained world models for CEM
//! planning (docs/design.md §4). Weights come from a loaded burn [`fastlewm_model::WorldModel`]; the
//! burn forward stays the reference, and the tests hold this one to it.
//!
//! Reading order: `cpu` (feature checks) -> `gelu` (activations) -> `norm` -> `packed` and `kernel` (the
//! micro-kernel) -> `gemm` (products, fused MLP) -> `attention`
//! -> `weights` (extraction and folding) -> `transformer` -> `vit` (encoder) -> `action` ->
//! `fast_lewm` -> `predictor` -> `lewm` -> `schedule` (the threads' shares) -> `engine` (the planner
//! interface) -> `select` (fused or burn) -> `flops`. Timing and benchmarks live in crates/bench.

pub mod action;
pub mod attention;
pub mod bf16;
pub mod cpu;
pub mod engine;
mod error;
pub mod fast_lewm;
pub mod flops;
pub mod gelu;
pub mod gemm;
pub mod gradients;
pub mod kernel;
pub mod lewm;
pub mod norm;
pub mod packed;
mod pages;
pub mod predictor;
pub mod random;
pub mod schedule;
pub mod scratch;
pub mod select;
pub mod transformer;
pub mod vit;
pub mod weights;

pub use bf16::Precision;
pub use engine::Engine;
pub use error::EngineError;
pub use flops::{DynamicsFlops, dynamics_flops, plan_dynamics_flops};
pub use random::randomise;
pub use select::{EngineKind, planning_model, planning_model_with_gradients};
