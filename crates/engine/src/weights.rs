//! Weights pulled out of a burn module once, as plain row-major f32, with the algebra that lets
//! the forward skip whole passes: an affine LayerNorm folded into the linear that follows it,
//! eval-mode BatchNorm folded into the linear before it, two linears with nothing between them
//! merged into one, and several linears over the same input concatenated into one wide GEMM.

use std::sync::OnceLock;

use burn::module::Param;
use burn::nn::{BatchNorm, LayerNorm, Linear};
use burn::prelude::*;

use crate::bf16::PackedBf16;
use crate::error::EngineError;
use crate::packed::PackedMatrix;

/// A float tensor's values, row-major.
pub fn values<const D: usize>(name: &str, t: Tensor<D>) -> Result<Vec<f32>, EngineError> {
    t.into_data()
        .convert::<f32>()
        .try_into_vec::<f32>()
        .map_err(|e| EngineError::Weight {
            name: name.to_string(),
            message: format!("{e:?}"),
        })
}

/// A learned tensor parameter's values.
pub fn param<const D: usize>(name: &str, p: &Param<Tensor<D>>) -> Result<Vec<f32>, EngineError> {
    values(name, p.val())
}

/// `y = x W + b` with `W` row-major `[d_in, d_out]` (burn's layout).
#[derive(Clone, Debug)]
pub struct Dense {
    pub w: Vec<f32>,
    pub b: Vec<f32>,
    pub d_in: usize,
    pub d_out: usize,
    /// `w` in the kernel's panel layout, made on first use (after all folding) and kept.
    packed: OnceLock<PackedMatrix>,
    /// The same in bf16 AMX tiles, made only if a bf16 engine runs this layer.
    packed_bf16: OnceLock<PackedBf16>,
}

impl Dense {
    pub fn new(w: Vec<f32>, b: Vec<f32>, d_in: usize, d_out: usize) -> Self {
        assert_eq!(w.len(), d_in * d_out);
        assert_eq!(b.len(), d_out);
        Self {
            w,
            b,
            d_in,
            d_out,
            packed: OnceLock::new(),
            packed_bf16: OnceLock::new(),
        }
    }

    /// The weights as the AMX bf16 kernel reads them.
    pub fn packed_bf16(&self) -> &PackedBf16 {
        self.packed_bf16
            .get_or_init(|| PackedBf16::new(&self.w, self.d_in, self.d_out))
    }

    /// The weights as the kernel reads them.
    pub fn packed(&self) -> &PackedMatrix {
        self.packed
            .get_or_init(|| PackedMatrix::new(&self.w, self.d_in, self.d_out))
    }

    pub fn from_linear(name: &str, l: &Linear) -> Result<Self, EngineError> {
        let [d_in, d_out] = l.weight.dims();
        let w = param(name, &l.weight)?;
        let b = match &l.bias {
            Some(b) => param(name, b)?,
            None => vec![0.0; d_out],
        };
        Ok(Self::new(w, b, d_in, d_out))
    }

    /// The layer applied to `x * gamma + beta` instead of `x`: W' = diag(gamma) W,
    /// b' = b + beta W (a LayerNorm's affine folded in).
    pub fn after_affine(mut self, a: &Affine) -> Self {
        self.packed = OnceLock::new();
        self.packed_bf16 = OnceLock::new();
        let mut bias: Vec<f64> = self.b.iter().map(|v| *v as f64).collect();
        for i in 0..self.d_in {
            let row = &mut self.w[i * self.d_out..(i + 1) * self.d_out];
            for (acc, w) in bias.iter_mut().zip(row.iter()) {
                *acc += a.beta[i] as f64 * *w as f64;
            }
            row.iter_mut().for_each(|w| *w *= a.gamma[i]);
        }
        self.b = bias.into_iter().map(|v| v as f32).collect();
        self
    }

    /// The layer followed by eval-mode BatchNorm: columns scaled by gamma / sqrt(var + eps),
    /// bias moved to (b - mean) * scale + beta.
    pub fn then_batch_norm(mut self, bn: &BatchNormStats) -> Self {
        self.packed = OnceLock::new();
        self.packed_bf16 = OnceLock::new();
        let scale: Vec<f64> = (0..self.d_out)
            .map(|j| bn.gamma[j] as f64 / (bn.var[j] as f64 + bn.eps).sqrt())
            .collect();
        for row in self.w.chunks_exact_mut(self.d_out) {
            row.iter_mut()
                .zip(&scale)
                .for_each(|(w, s)| *w = (*w as f64 * s) as f32);
        }
        for (j, b) in self.b.iter_mut().enumerate() {
            *b = ((*b as f64 - bn.mean[j] as f64) * scale[j] + bn.beta[j] as f64) as f32;
        }
        self
    }

    /// `next(self(x))` as one layer (no activation between them).
    pub fn then(&self, next: &Dense) -> Dense {
        assert_eq!(self.d_out, next.d_in);
        let (n, k) = (next.d_out, self.d_out);
        let mut w = vec![0f32; self.d_in * n];
        for i in 0..self.d_in {
            for j in 0..n {
                let s: f64 = (0..k)
                    .map(|t| self.w[i * k + t] as f64 * next.w[t * n + j] as f64)
                    .sum();
                w[i * n + j] = s as f32;
            }
        }
        let b = (0..n)
            .map(|j| {
                let s: f64 = (0..k).map(|t| self.b[t] as f64 * next.w[t * n + j] as f64).sum();
                (s + next.b[j] as f64) as f32
            })
            .collect();
        Dense::new(w, b, self.d_in, n)
    }

    /// Several layers over the same input side by side: one GEMM instead of many.
    pub fn concat_outputs(layers: &[Dense]) -> Dense {
        let d_in = layers[0].d_in;
        assert!(layers.iter().all(|l| l.d_in == d_in));
        let d_out: usize = layers.iter().map(|l| l.d_out).sum();
        let mut w = Vec::with_capacity(d_in * d_out);
        for i in 0..d_in {
            for l in layers {
                w.extend_from_slice(&l.w[i * l.d_out..(i + 1) * l.d_out]);
            }
        }
        let b = layers.iter().flat_map(|l| l.b.iter().copied()).collect();
        Dense::new(w, b, d_in, d_out)
    }

    /// The output columns `cols`, in that order, as a layer of their own (a product's outputs
    /// regrouped, or split between two products).
    pub fn columns(&self, cols: &[usize]) -> Dense {
        assert!(cols.iter().all(|&j| j < self.d_out));
        let w = (0..self.d_in)
            .flat_map(|i| cols.iter().map(move |&j| self.w[i * self.d_out + j]))
            .collect();
        Dense::new(w, cols.iter().map(|&j| self.b[j]).collect(), self.d_in, cols.len())
    }
}

/// A LayerNorm's affine part (gamma, beta) and epsilon.
#[derive(Clone, Debug)]
pub struct Affine {
    pub gamma: Vec<f32>,
    pub beta: Vec<f32>,
    pub eps: f32,
}

impl Affine {
    /// burn keeps the epsilon private; the caller passes the one the model was built with.
    pub fn from_layer_norm(name: &str, ln: &LayerNorm, eps: f64) -> Result<Self, EngineError> {
        let gamma = param(name, &ln.gamma)?;
        let beta = match &ln.beta {
            Some(b) => param(name, b)?,
            None => vec![0.0; gamma.len()],
        };
        Ok(Self {
            gamma,
            beta,
            eps: eps as f32,
        })
    }
}

/// Eval-mode BatchNorm: running statistics and affine.
#[derive(Clone, Debug)]
pub struct BatchNormStats {
    pub gamma: Vec<f32>,
    pub beta: Vec<f32>,
    pub mean: Vec<f32>,
    pub var: Vec<f32>,
    pub eps: f64,
}

impl BatchNormStats {
    pub fn from_batch_norm(name: &str, bn: &BatchNorm) -> Result<Self, EngineError> {
        Ok(Self {
            gamma: param(name, &bn.gamma)?,
            beta: param(name, &bn.beta)?,
            mean: values(name, bn.running_mean.value())?,
            var: values(name, bn.running_var.value())?,
            eps: bn.epsilon,
        })
    }
}

/// The projector MLP (Linear -> BatchNorm -> GELU -> Linear) with the BatchNorm folded into
/// the first linear; `pre` optionally folds a LayerNorm affine in front of it.
#[derive(Clone, Debug)]
pub struct ProjectorWeights {
    pub fc1: Dense,
    pub fc2: Dense,
}

impl ProjectorWeights {
    pub fn new(
        name: &str,
        p: &fastlewm_model::projector::Projector,
        pre: Option<&Affine>,
    ) -> Result<Self, EngineError> {
        let mut fc1 = Dense::from_linear(name, &p.fc1)?;
        if let Some(a) = pre {
            fc1 = fc1.after_affine(a);
        }
        let fc1 = fc1.then_batch_norm(&BatchNormStats::from_batch_norm(name, &p.norm)?);
        Ok(Self {
            fc1,
            fc2: Dense::from_linear(name, &p.fc2)?,
        })
    }
}
