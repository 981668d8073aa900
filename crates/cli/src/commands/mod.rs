pub mod bench;
pub mod collect;
pub mod dataset;
pub mod demo;
pub mod eval;
pub mod model_info;
pub mod torch_ref;
pub mod train;
