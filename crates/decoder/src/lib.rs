//! Decoder visualisation (docs/model.md §6, optional in the paper): the world models never reconstruct
//! pixels, so to *look* at a predicted latent we train a separate conv decoder on frozen
//! latents of real frames, then decode open-loop predictions and lay them out beside the true
//! frames as image strips.

pub mod fit;
pub mod net;
pub mod strip;

pub use fit::{DecoderFit, FitConfig, FitReport, fit_decoder};
pub use net::{ConvDecoder, DecoderConfig};
pub use strip::{StripRow, render_strips};
