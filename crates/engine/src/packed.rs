//! Weight matrices re-laid once into the micro-kernel's column panels, so no product repacks
//! its weights on every call (the `gemm` crate did, ~10% of a plan).
//!
//! Layout: `W [k, n]` row-major becomes `ceil(n / NR)` panels; panel `p` holds rows `0..k` of
//! columns `p*NR..(p+1)*NR`, each row `NR` contiguous floats (zero past column `n`). A k-block of
//! a panel is then one contiguous, L1-sized run the kernel streams through.

use crate::pages::PageBuf;

/// Columns per panel: four AVX-512 registers.
pub const NR: usize = 64;

#[derive(Clone, Debug)]
pub struct PackedMatrix {
    data: PageBuf,
    k: usize,
    n: usize,
}

impl PackedMatrix {
    /// Packs row-major `w` (`[k, n]`).
    pub fn new(w: &[f32], k: usize, n: usize) -> Self {
        assert_eq!(w.len(), k * n, "packed matrix: {} values for [{k}, {n}]", w.len());
        let panels = n.div_ceil(NR);
        let mut data = PageBuf::zeroed(panels * k * NR);
        for (p, panel) in data.chunks_exact_mut((k * NR).max(1)).enumerate().take(panels) {
            let (c0, cols) = (p * NR, NR.min(n - p * NR));
            for (kk, row) in panel.chunks_exact_mut(NR).enumerate() {
                row[..cols].copy_from_slice(&w[kk * n + c0..kk * n + c0 + cols]);
            }
        }
        Self { data, k, n }
    }

    pub fn k(&self) -> usize {
        self.k
    }

    pub fn n(&self) -> usize {
        self.n
    }

    pub fn panels(&self) -> usize {
        self.n.div_ceil(NR)
    }

    /// Rows `k0..k0 + kc` of panel `p`, `kc * NR` floats.
    pub fn block(&self, p: usize, k0: usize, kc: usize) -> &[f32] {
        let start = (p * self.k + k0) * NR;
        &self.data[start..start + kc * NR]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn panels_hold_the_columns_and_zero_padding() {
        let (k, n) = (3, NR + 5);
        let w: Vec<f32> = (0..k * n).map(|i| i as f32 + 1.0).collect();
        let p = PackedMatrix::new(&w, k, n);
        assert_eq!(p.panels(), 2);
        for kk in 0..k {
            for j in 0..2 * NR {
                let (panel, c) = (j / NR, j % NR);
                let got = p.block(panel, kk, 1)[c];
                let want = if j < n { w[kk * n + j] } else { 0.0 };
                assert_eq!(got, want, "k {kk} column {j}");
            }
        }
    }
}
