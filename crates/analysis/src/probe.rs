//! Probing a frozen encoder (docs/model.md §6, the paper's PushT table): how linearly (ridge) and how
//! non-linearly (a small MLP) physical properties can be read off the latents. Targets are
//! standardised with training statistics, so test MSE is in units of the target's variance.

// Dense linear algebra reads best with explicit indices.
#![allow(clippy::needless_range_loop)]

use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

/// Row-major `[n, d]` matrix.
#[derive(Debug, Clone)]
pub struct Matrix {
    pub rows: usize,
    pub cols: usize,
    pub data: Vec<f64>,
}

impl Matrix {
    pub fn new(rows: usize, cols: usize, data: Vec<f64>) -> Self {
        assert_eq!(data.len(), rows * cols);
        Matrix { rows, cols, data }
    }
    pub fn row(&self, i: usize) -> &[f64] {
        &self.data[i * self.cols..(i + 1) * self.cols]
    }
    pub fn select(&self, idx: &[usize]) -> Matrix {
        Matrix::new(
            idx.len(),
            self.cols,
            idx.iter().flat_map(|&i| self.row(i).to_vec()).collect(),
        )
    }
}

/// Per-column mean and std of `m` (std floored at 1e-8).
pub fn column_stats(m: &Matrix) -> (Vec<f64>, Vec<f64>) {
    let n = m.rows as f64;
    let mean: Vec<f64> = (0..m.cols)
        .map(|j| (0..m.rows).map(|i| m.row(i)[j]).sum::<f64>() / n)
        .collect();
    let std = (0..m.cols)
        .map(|j| {
            ((0..m.rows).map(|i| (m.row(i)[j] - mean[j]).powi(2)).sum::<f64>() / n)
                .sqrt()
                .max(1e-8)
        })
        .collect();
    (mean, std)
}

/// `(m - mean) / std` per column.
pub fn standardise(m: &Matrix, mean: &[f64], std: &[f64]) -> Matrix {
    let data = (0..m.rows).flat_map(|i| {
        m.row(i)
            .iter()
            .enumerate()
            .map(|(j, v)| (v - mean[j]) / std[j])
            .collect::<Vec<_>>()
    });
    Matrix::new(m.rows, m.cols, data.collect())
}

/// Pearson correlation of two equally long samples (0 when either is constant).
pub fn pearson(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len() as f64;
    let (ma, mb) = (a.iter().sum::<f64>() / n, b.iter().sum::<f64>() / n);
    let cov: f64 = a.iter().zip(b).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let (va, vb): (f64, f64) = (
        a.iter().map(|x| (x - ma).powi(2)).sum(),
        b.iter().map(|y| (y - mb).powi(2)).sum(),
    );
    if va <= 0.0 || vb <= 0.0 {
        0.0
    } else {
        cov / (va * vb).sqrt()
    }
}

/// Solves the symmetric positive definite system `a x = b` (Cholesky), `a` is `[n, n]`.
fn solve_spd(mut a: Vec<f64>, mut b: Vec<f64>, n: usize, k: usize) -> Vec<f64> {
    for j in 0..n {
        let mut d = a[j * n + j];
        for p in 0..j {
            d -= a[j * n + p] * a[j * n + p];
        }
        let d = d.max(1e-12).sqrt();
        a[j * n + j] = d;
        for i in j + 1..n {
            let mut s = a[i * n + j];
            for p in 0..j {
                s -= a[i * n + p] * a[j * n + p];
            }
            a[i * n + j] = s / d;
        }
    }
    for c in 0..k {
        for i in 0..n {
            let mut s = b[i * k + c];
            for p in 0..i {
                s -= a[i * n + p] * b[p * k + c];
            }
            b[i * k + c] = s / a[i * n + i];
        }
        for i in (0..n).rev() {
            let mut s = b[i * k + c];
            for p in i + 1..n {
                s -= a[p * n + i] * b[p * k + c];
            }
            b[i * k + c] = s / a[i * n + i];
        }
    }
    b
}

/// A linear read-out `y = [x, 1] W`, fitted in closed form.
#[derive(Debug, Clone)]
pub struct Ridge {
    /// `[d + 1, k]`, last row the bias.
    pub w: Vec<f64>,
    pub d: usize,
    pub k: usize,
}

impl Ridge {
    /// Minimises `||[x,1] W - y||^2 + lambda ||W_x||^2` (the bias is not penalised).
    pub fn fit(x: &Matrix, y: &Matrix, lambda: f64) -> Ridge {
        let (d, k) = (x.cols + 1, y.cols);
        let mut xtx = vec![0f64; d * d];
        let mut xty = vec![0f64; d * k];
        for i in 0..x.rows {
            let xi: Vec<f64> = x.row(i).iter().copied().chain(std::iter::once(1.0)).collect();
            for a in 0..d {
                for b in 0..d {
                    xtx[a * d + b] += xi[a] * xi[b];
                }
                for c in 0..k {
                    xty[a * k + c] += xi[a] * y.row(i)[c];
                }
            }
        }
        for a in 0..d - 1 {
            xtx[a * d + a] += lambda;
        }
        Ridge {
            w: solve_spd(xtx, xty, d, k),
            d: x.cols,
            k,
        }
    }

    pub fn predict(&self, x: &Matrix) -> Matrix {
        let mut out = vec![0f64; x.rows * self.k];
        for i in 0..x.rows {
            for c in 0..self.k {
                let mut s = self.w[self.d * self.k + c];
                for (a, v) in x.row(i).iter().enumerate() {
                    s += v * self.w[a * self.k + c];
                }
                out[i * self.k + c] = s;
            }
        }
        Matrix::new(x.rows, self.k, out)
    }
}

/// A one-hidden-layer ReLU MLP trained with Adam on MSE, early-stopped on a validation set.
#[derive(Debug, Clone)]
pub struct MlpProbe {
    w1: Vec<f64>,
    b1: Vec<f64>,
    w2: Vec<f64>,
    b2: Vec<f64>,
    h: usize,
    k: usize,
}

/// MLP probe training settings.
#[derive(Debug, Clone, Copy)]
pub struct MlpConfig {
    pub hidden: usize,
    pub lr: f64,
    pub epochs: usize,
    pub batch: usize,
    /// Stop after this many epochs without a better validation loss.
    pub patience: usize,
    pub seed: u64,
}

impl Default for MlpConfig {
    fn default() -> Self {
        MlpConfig {
            hidden: 256,
            lr: 1e-3,
            epochs: 200,
            batch: 64,
            patience: 10,
            seed: 0,
        }
    }
}

impl MlpProbe {
    fn forward_row(&self, x: &[f64], hidden: &mut [f64], out: &mut [f64]) {
        for j in 0..self.h {
            let mut s = self.b1[j];
            for (a, v) in x.iter().enumerate() {
                s += v * self.w1[a * self.h + j];
            }
            hidden[j] = s.max(0.0);
        }
        for c in 0..self.k {
            let mut s = self.b2[c];
            for j in 0..self.h {
                s += hidden[j] * self.w2[j * self.k + c];
            }
            out[c] = s;
        }
    }

    pub fn predict(&self, x: &Matrix) -> Matrix {
        let (mut hid, mut out) = (vec![0f64; self.h], vec![0f64; x.rows * self.k]);
        for i in 0..x.rows {
            self.forward_row(x.row(i), &mut hid, &mut out[i * self.k..(i + 1) * self.k]);
        }
        Matrix::new(x.rows, self.k, out)
    }

    /// Trains on (x, y); keeps the parameters of the epoch with the lowest validation MSE.
    pub fn fit(x: &Matrix, y: &Matrix, val_x: &Matrix, val_y: &Matrix, cfg: &MlpConfig) -> MlpProbe {
        let (d, h, k) = (x.cols, cfg.hidden, y.cols);
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        let mut init = |n: usize, fan_in: usize| -> Vec<f64> {
            let s = (2.0 / fan_in as f64).sqrt();
            (0..n)
                .map(|_| (rng.random::<f64>() * 2.0 - 1.0) * s * 3f64.sqrt() / 2.0)
                .collect()
        };
        let mut m = MlpProbe {
            w1: init(d * h, d),
            b1: vec![0.0; h],
            w2: init(h * k, h),
            b2: vec![0.0; k],
            h,
            k,
        };
        let sizes = [d * h, h, h * k, k];
        let mut adam_m: Vec<Vec<f64>> = sizes.iter().map(|&n| vec![0.0; n]).collect();
        let mut adam_v = adam_m.clone();
        let (b1, b2, eps) = (0.9, 0.999, 1e-8);
        let mut t = 0i32;
        let mut best = (mse(&m.predict(val_x), val_y), m.clone());
        let mut since = 0;
        let mut order: Vec<usize> = (0..x.rows).collect();
        let (mut hid, mut out) = (vec![0f64; h], vec![0f64; k]);
        for _ in 0..cfg.epochs {
            order.shuffle(&mut rng);
            for chunk in order.chunks(cfg.batch) {
                let mut g: Vec<Vec<f64>> = sizes.iter().map(|&n| vec![0.0; n]).collect();
                for &i in chunk {
                    let xi = x.row(i);
                    m.forward_row(xi, &mut hid, &mut out);
                    let dout: Vec<f64> = (0..k)
                        .map(|c| 2.0 * (out[c] - y.row(i)[c]) / (chunk.len() * k) as f64)
                        .collect();
                    for j in 0..h {
                        let mut dh = 0.0;
                        for c in 0..k {
                            g[2][j * k + c] += hid[j] * dout[c];
                            dh += m.w2[j * k + c] * dout[c];
                        }
                        if hid[j] > 0.0 {
                            g[1][j] += dh;
                            for (a, v) in xi.iter().enumerate() {
                                g[0][a * h + j] += v * dh;
                            }
                        }
                    }
                    for c in 0..k {
                        g[3][c] += dout[c];
                    }
                }
                t += 1;
                let params: [&mut Vec<f64>; 4] = [&mut m.w1, &mut m.b1, &mut m.w2, &mut m.b2];
                for (p, ((gp, mp), vp)) in params
                    .into_iter()
                    .zip(g.iter().zip(adam_m.iter_mut()).zip(adam_v.iter_mut()))
                {
                    for q in 0..p.len() {
                        mp[q] = b1 * mp[q] + (1.0 - b1) * gp[q];
                        vp[q] = b2 * vp[q] + (1.0 - b2) * gp[q] * gp[q];
                        let (mh, vh) = (mp[q] / (1.0 - b1.powi(t)), vp[q] / (1.0 - b2.powi(t)));
                        p[q] -= cfg.lr * mh / (vh.sqrt() + eps);
                    }
                }
            }
            let v = mse(&m.predict(val_x), val_y);
            if v < best.0 {
                best = (v, m.clone());
                since = 0;
            } else {
                since += 1;
                if since >= cfg.patience {
                    break;
                }
            }
        }
        best.1
    }
}

/// Mean squared error over all elements.
pub fn mse(pred: &Matrix, y: &Matrix) -> f64 {
    pred.data.iter().zip(&y.data).map(|(a, b)| (a - b).powi(2)).sum::<f64>() / y.data.len().max(1) as f64
}

/// One row of the probing table.
#[derive(Debug, Clone, Serialize)]
pub struct ProbeScore {
    pub property: String,
    pub probe: String,
    pub mse: f64,
    pub pearson_r: f64,
}

/// Test MSE (standardised targets) and the mean Pearson r over the target's columns.
pub fn score(property: &str, probe: &str, pred: &Matrix, y: &Matrix) -> ProbeScore {
    let r = (0..y.cols)
        .map(|c| {
            let a: Vec<f64> = (0..y.rows).map(|i| pred.row(i)[c]).collect();
            let b: Vec<f64> = (0..y.rows).map(|i| y.row(i)[c]).collect();
            pearson(&a, &b)
        })
        .sum::<f64>()
        / y.cols as f64;
    ProbeScore {
        property: property.into(),
        probe: probe.into(),
        mse: mse(pred, y),
        pearson_r: r,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn synthetic(n: usize, seed: u64, f: impl Fn(&[f64]) -> f64) -> (Matrix, Matrix) {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let x: Vec<f64> = (0..n * 3).map(|_| rng.random::<f64>() * 4.0 - 2.0).collect();
        let y: Vec<f64> = x.chunks(3).map(&f).collect();
        (Matrix::new(n, 3, x), Matrix::new(n, 1, y))
    }

    #[test]
    fn pearson_of_known_samples() {
        assert!((pearson(&[1.0, 2.0, 3.0], &[2.0, 4.0, 6.0]) - 1.0).abs() < 1e-12);
        assert!((pearson(&[1.0, 2.0, 3.0], &[3.0, 2.0, 1.0]) + 1.0).abs() < 1e-12);
        assert!((pearson(&[1.0, 2.0, 3.0, 4.0], &[1.0, -1.0, -1.0, 1.0])).abs() < 1e-12);
        assert_eq!(pearson(&[1.0, 1.0], &[1.0, 2.0]), 0.0);
    }

    #[test]
    fn ridge_recovers_a_linear_map_and_shrinks_with_lambda() {
        let (x, y) = synthetic(200, 1, |v| 1.5 * v[0] - 2.0 * v[1] + 0.5 * v[2] + 3.0);
        let r = Ridge::fit(&x, &y, 1e-9);
        let w: Vec<f64> = r.w.clone();
        for (got, want) in w.iter().zip([1.5, -2.0, 0.5, 3.0]) {
            assert!((got - want).abs() < 1e-6, "{w:?}");
        }
        assert!(mse(&r.predict(&x), &y) < 1e-10);
        let shrunk = Ridge::fit(&x, &y, 1e4);
        assert!(shrunk.w[0].abs() < 0.5 * 1.5, "{:?}", shrunk.w);
    }

    #[test]
    fn mlp_probe_beats_the_linear_one_on_a_nonlinear_target() {
        let f = |v: &[f64]| v[0] * v[0] + (2.0 * v[1]).sin();
        let (x, y) = synthetic(800, 2, f);
        let (vx, vy) = synthetic(200, 3, f);
        let (tx, ty) = synthetic(300, 4, f);
        let lin = mse(&Ridge::fit(&x, &y, 1e-3).predict(&tx), &ty);
        let cfg = MlpConfig {
            hidden: 64,
            lr: 3e-3,
            epochs: 150,
            batch: 32,
            patience: 15,
            seed: 5,
        };
        let mlp = mse(&MlpProbe::fit(&x, &y, &vx, &vy, &cfg).predict(&tx), &ty);
        assert!(mlp < 0.5 * lin, "mlp {mlp} vs linear {lin}");
    }
}
