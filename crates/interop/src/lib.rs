//! fastlewm-interop: the LeWM ecosystem's files in and out.
//!
//! Reading order: `tensors` (named host tensors, safetensors I/O) -> `torch_pt` (`torch.save`
//! files: state dicts, Lightning checkpoints, pickled modules) -> `lewm_config` (LeWM's model
//! config <-> ours) -> `release_config` (the Fast-LeWM release's checkpoints <-> our config,
//! from tensor shapes) -> `lewm_keys` (every LeWM or release state-dict key <-> our parameter,
//! with the layout change) -> `lewm_checkpoint` (import/export of whole checkpoints and run
//! directories) -> `resize` (frame resizing on import) -> `h5` (stable-worldmodel HDF5
//! datasets, feature `hdf5`).

mod error;
#[cfg(feature = "hdf5")]
pub mod h5;
pub mod lewm_checkpoint;
pub mod lewm_config;
pub mod lewm_keys;
pub mod release_config;
pub mod resize;
pub mod tensors;
pub mod torch_pt;

pub use error::InteropError;
pub use lewm_checkpoint::{
    RunContext, export_lewm, import_lewm, lewm_to_ours, ours_to_lewm, read_lewm_config, read_lewm_weights,
};
