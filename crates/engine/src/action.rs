//! Action-block embedding, Linear(5A -> 10) -> Linear(10 -> hidden) -> SiLU -> Linear(hidden -> D).
//! The first two linears have nothing between them, so they are merged into one.

use fastlewm_model::action::ActionEmbedder;

use crate::bf16::Precision;
use crate::error::EngineError;
use crate::gelu::Activation;
use crate::gemm::{Mode, mlp};
use crate::kernel::Lhs;
use crate::weights::Dense;

pub struct ActionWeights {
    /// bottleneck then fc1, merged: [block_dim, hidden].
    pub first: Dense,
    pub fc2: Dense,
}

impl ActionWeights {
    pub fn new(name: &str, a: &ActionEmbedder) -> Result<Self, EngineError> {
        let bottleneck = Dense::from_linear(name, &a.bottleneck)?;
        let fc1 = Dense::from_linear(name, &a.fc1)?;
        Ok(Self {
            first: bottleneck.then(&fc1),
            fc2: Dense::from_linear(name, &a.fc2)?,
        })
    }

    pub fn block_dim(&self) -> usize {
        self.first.d_in
    }

    /// `rows` blocks -> `rows` action tokens in `out` (`[rows, D]`); `hidden` is scratch of
    /// `rows * hidden`. Blocked by hidden units like every MLP here: the first product's 10 inputs
    /// make it store-bound, and its whole `[rows, hidden]` output left L1 before SiLU read it.
    pub fn embed(&self, blocks: &[f32], rows: usize, hidden: &mut [f32], out: &mut [f32], p: Precision) {
        let hidden = &mut hidden[..rows * self.first.d_out];
        let a = Lhs::new(blocks, rows, self.first.d_in);
        mlp(a, &self.first, Activation::Silu, &self.fc2, hidden, out, Mode::new(p));
    }
}
