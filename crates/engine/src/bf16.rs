//! Opt-in bf16 products on AMX (`Precision::Bf16`): weights rounded to bf16 once, activations
//! rounded per product, accumulation in fp32 tiles.
//!
//! Why AMX through inline assembly: in Rust 1.95 the AMX intrinsics (`_tile_loadd`,
//! `_tile_dpbf16ps`) and the `amx-tile` target feature are unstable (rust-lang/rust#126622),
//! while `asm!` is stable and the assembler knows the instructions. The stable alternative,
//! AVX-512 BF16's `_mm512_dpbf16_ps`, measured 2.6x *slower* than fp32 FMA on this CPU (65 vs 170
//! GFLOP/s on one core in a register-only loop), so it is no way to a faster engine.
//!
//! Tiles: C 16 x 16 fp32, A 16 rows x 32 bf16, B 16 k-pairs x 16 columns (VNNI pairs). A 32 x 32
//! block of `y` is four C tiles (tmm0-3), fed by two A tiles (tmm4-5) and two B tiles (tmm6-7).
//! Linux must grant the process the tile-data state first (`arch_prctl(ARCH_REQ_XCOMP_PERM)`).

use std::cell::RefCell;
use std::sync::OnceLock;

use crate::kernel::{Lhs, Out, Part, check_operands};

/// Number format of the dynamics' matrix products, passed with every product (the engine
/// fixes it per call; the encoder always runs fp32).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Precision {
    #[default]
    F32,
    /// bf16 inputs, fp32 accumulation, on AMX (falls back to fp32 without it).
    Bf16,
}

impl Precision {
    /// Whether products in this precision run on AMX here.
    pub fn on_amx(self) -> bool {
        self == Precision::Bf16 && amx_available()
    }
}

thread_local! {
    /// Scratch: this thread's activations rounded to bf16 for the current product.
    static ROWS: RefCell<Vec<u16>> = const { RefCell::new(Vec::new()) };
}

/// Whether bf16 products can run on AMX here (CPU support and the kernel's permission).
pub fn amx_available() -> bool {
    static READY: OnceLock<bool> = OnceLock::new();
    #[cfg(target_arch = "x86_64")]
    return *READY.get_or_init(amx::request);
    #[cfg(not(target_arch = "x86_64"))]
    false
}

/// fp32 -> bf16, round to nearest even (what the hardware conversion does).
#[inline(always)]
pub fn to_bf16(v: f32) -> u16 {
    let b = v.to_bits();
    ((b + 0x7fff + ((b >> 16) & 1)) >> 16) as u16
}

/// bf16 -> fp32 (exact).
pub fn from_bf16(v: u16) -> f32 {
    f32::from_bits((v as u32) << 16)
}

/// K per tile step (32 bf16 = 64 bytes, one tile row).
const KT: usize = 32;
/// Columns per panel (two C tiles of 16).
const NP: usize = 32;

/// `W [k, n]` in bf16 tiles: panel `p` (32 columns), k-step `c` (32 rows), half `h` (16
/// columns) is one 16 x 64-byte B tile at `((p * ksteps + c) * 2 + h) * 512` elements; element
/// (pair r, column j, e) = `W[c*32 + 2r + e, p*32 + h*16 + j]`, zero outside `W`.
#[derive(Clone, Debug)]
pub struct PackedBf16 {
    data: Vec<u16>,
    k: usize,
    n: usize,
}

impl PackedBf16 {
    pub fn new(w: &[f32], k: usize, n: usize) -> Self {
        assert_eq!(w.len(), k * n);
        let (ksteps, panels) = (k.div_ceil(KT), n.div_ceil(NP));
        let mut data = vec![0u16; panels * ksteps * 2 * 512];
        for kk in 0..k {
            let (c, r, e) = (kk / KT, (kk % KT) / 2, kk % 2);
            for j in 0..n {
                let (p, h, jj) = (j / NP, (j % NP) / 16, j % 16);
                data[((p * ksteps + c) * 2 + h) * 512 + r * 32 + jj * 2 + e] = to_bf16(w[kk * n + j]);
            }
        }
        Self { data, k, n }
    }

    fn ksteps(&self) -> usize {
        self.k.div_ceil(KT)
    }
}

/// `y[r, j] = bias[j] + sum_k bf16(x[r, k]) bf16(W[k, j])` (fp32 sums), as
/// [`crate::kernel::matmul_bias`]. Callers check [`amx_available`] first.
pub fn matmul_bias(a: Lhs, w: &PackedBf16, bias: &[f32], y: Out) {
    assert_eq!(bias.len(), w.n, "matmul: bias width");
    matmul_part(a, w, &Part::whole(w.k, w.n, bias, crate::kernel::Then::NONE), y);
}

/// [`crate::kernel::matmul_part`] in bf16: columns `part.cols` and inner indices `part.ks` of
/// `W` only, `x` starting at column `ks.start`. Both ranges start on a 32 boundary. The
/// activation is the caller's to apply after, and AMX products take no prefetch hint.
pub fn matmul_part(a: Lhs, w: &PackedBf16, part: &Part, y: Out) {
    let (x, rows, ldx) = (a.x, a.rows, a.ld);
    let (y, ldy) = (y.y, y.ld);
    let (cols, ks, start) = (part.cols.clone(), part.ks.clone(), part.start);
    let (n, kw) = (cols.len(), ks.len());
    if rows == 0 || n == 0 {
        return;
    }
    assert!(amx_available(), "bf16 products need AMX");
    assert!(
        cols.start.is_multiple_of(NP) && cols.end <= w.n && ks.start.is_multiple_of(KT) && ks.end <= w.k,
        "bf16 matmul: columns {cols:?} of {}, k {ks:?} of {}",
        w.n,
        w.k
    );
    check_operands(a, kw, y, ldy, &cols, start);
    ROWS.with_borrow_mut(|a| {
        // Rows padded to tiles of 16, k to steps of 32, both with zeros (so the weights of a
        // partial last step meet zeros).
        let (rows_p, kp) = (rows.next_multiple_of(16), kw.next_multiple_of(KT));
        a.clear();
        a.resize(rows_p * kp, 0);
        for r in 0..rows {
            let (src, dst) = (&x[r * ldx..r * ldx + kw], &mut a[r * kp..r * kp + kw]);
            dst.iter_mut().zip(src).for_each(|(d, s)| *d = to_bf16(*s));
        }
        // SAFETY: AMX is available (asserted); `a` holds rows_p x kp bf16, `w` its full tiles,
        // and every write to y is bounds-checked inside.
        #[cfg(target_arch = "x86_64")]
        unsafe {
            amx::product(a, rows, rows_p, kp, w, cols, ks.start / KT, start, y, ldy)
        };
    });
}

#[cfg(target_arch = "x86_64")]
mod amx {
    use std::arch::asm;

    use std::ops::Range;

    use super::{KT, NP, PackedBf16};
    use crate::kernel::Start;

    /// CPU has AMX-TILE, AMX-BF16 (CPUID 7.0 EDX bits 24, 22) and Linux grants the tile state.
    pub fn request() -> bool {
        #[cfg(target_os = "linux")]
        {
            let leaf = std::arch::x86_64::__cpuid_count(7, 0);
            if leaf.edx & (1 << 24) == 0 || leaf.edx & (1 << 22) == 0 {
                return false;
            }
            const SYS_ARCH_PRCTL: usize = 158;
            const ARCH_REQ_XCOMP_PERM: usize = 0x1023;
            const XFEATURE_XTILEDATA: usize = 18;
            let ret: isize;
            // SAFETY: arch_prctl(ARCH_REQ_XCOMP_PERM, XTILEDATA) only changes which extended
            // states this process may use; syscall clobbers rcx and r11.
            unsafe {
                asm!(
                    "syscall",
                    inlateout("rax") SYS_ARCH_PRCTL as isize => ret,
                    in("rdi") ARCH_REQ_XCOMP_PERM,
                    in("rsi") XFEATURE_XTILEDATA,
                    lateout("rcx") _,
                    lateout("r11") _,
                    options(nostack),
                );
            }
            ret == 0
        }
        #[cfg(not(target_os = "linux"))]
        false
    }

    /// Palette 1, all eight tiles 16 rows x 64 bytes.
    fn config() -> [u8; 64] {
        let mut cfg = [0u8; 64];
        cfg[0] = 1;
        for t in 0..8 {
            cfg[16 + 2 * t..18 + 2 * t].copy_from_slice(&64u16.to_le_bytes());
            cfg[48 + t] = 16;
        }
        cfg
    }

    /// # Safety
    /// AMX granted; `a` is `rows_p x kp` bf16 (rows_p a multiple of 16, kp of 32) for the k-steps
    /// from `step0` on, which `w` has; `y` rows `0..rows` of `cols.len()` columns at stride `ldy`
    /// exist.
    #[allow(clippy::too_many_arguments)]
    pub unsafe fn product(
        a: &[u16],
        rows: usize,
        rows_p: usize,
        kp: usize,
        w: &PackedBf16,
        cols: Range<usize>,
        step0: usize,
        start: Start,
        y: &mut [f32],
        ldy: usize,
    ) {
        let ksteps = w.ksteps();
        let steps = kp / KT;
        debug_assert!(step0 + steps <= ksteps);
        let cfg = config();
        let a_stride = kp * 2;
        let mut out = [0f32; 32 * 32];
        // SAFETY: cfg is a valid palette-1 configuration.
        unsafe { asm!("ldtilecfg [{}]", in(reg) cfg.as_ptr(), options(nostack, readonly)) };
        for p in cols.start / NP..cols.end.div_ceil(NP) {
            let (c0, width) = (p * NP, NP.min(cols.end - p * NP));
            let yc = c0 - cols.start;
            for r0 in (0..rows_p).step_by(32) {
                let two = r0 + 32 <= rows_p;
                // SAFETY (the asm blocks): every tile load reads 16 rows of 64 bytes inside `a`
                // (rows r0..r0 + 32 < rows_p, or 16 when `two` is false) or inside `w.data`
                // (whole 512-element tiles); stores go to `out`, 32 rows of 128 bytes.
                unsafe {
                    asm!(
                        "tilezero tmm0",
                        "tilezero tmm1",
                        "tilezero tmm2",
                        "tilezero tmm3",
                        options(nostack, nomem)
                    );
                    for c in 0..steps {
                        let a0 = a.as_ptr().add(r0 * kp + c * KT);
                        let b0 = w.data.as_ptr().add((p * ksteps + step0 + c) * 2 * 512);
                        asm!(
                            "tileloadd tmm4, [{a} + {sa}*1]",
                            "tileloadd tmm6, [{b} + {sb}*1]",
                            "tileloadd tmm7, [{b1} + {sb}*1]",
                            "tdpbf16ps tmm0, tmm4, tmm6",
                            "tdpbf16ps tmm1, tmm4, tmm7",
                            a = in(reg) a0,
                            sa = in(reg) a_stride,
                            b = in(reg) b0,
                            b1 = in(reg) b0.add(512),
                            sb = in(reg) 64usize,
                            options(nostack, readonly),
                        );
                        if two {
                            asm!(
                                "tileloadd tmm5, [{a} + {sa}*1]",
                                "tdpbf16ps tmm2, tmm5, tmm6",
                                "tdpbf16ps tmm3, tmm5, tmm7",
                                a = in(reg) a0.add(16 * kp),
                                sa = in(reg) a_stride,
                                options(nostack, readonly),
                            );
                        }
                    }
                    let o = out.as_mut_ptr();
                    asm!(
                        "tilestored [{o} + {s}*1], tmm0",
                        "tilestored [{o1} + {s}*1], tmm1",
                        "tilestored [{o2} + {s}*1], tmm2",
                        "tilestored [{o3} + {s}*1], tmm3",
                        o = in(reg) o,
                        o1 = in(reg) o.add(16),
                        o2 = in(reg) o.add(16 * 32),
                        o3 = in(reg) o.add(16 * 32 + 16),
                        s = in(reg) 128usize,
                        options(nostack),
                    );
                }
                let valid = rows.saturating_sub(r0).min(if two { 32 } else { 16 });
                for i in 0..valid {
                    let dst = &mut y[(r0 + i) * ldy + yc..(r0 + i) * ldy + yc + width];
                    let src = &out[i * 32..i * 32 + width];
                    match start {
                        Start::Bias(bias) => {
                            for ((d, s), b) in dst.iter_mut().zip(src).zip(&bias[c0..c0 + width]) {
                                *d = s + b;
                            }
                        }
                        Start::Add => dst.iter_mut().zip(src).for_each(|(d, s)| *d += s),
                    }
                }
            }
        }
        // SAFETY: releases this thread's tile state; nothing else here uses it.
        unsafe { asm!("tilerelease", options(nostack, nomem)) };
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernel::Start;

    #[test]
    fn rounding_is_to_nearest_even() {
        assert_eq!(to_bf16(1.0), 0x3f80);
        assert_eq!(from_bf16(to_bf16(1.0 + 1.0 / 256.0)), 1.0); // tie, to even
        assert_eq!(from_bf16(to_bf16(1.0 + 3.0 / 256.0)), 1.0 + 4.0 / 256.0); // tie, to even
        assert_eq!(from_bf16(to_bf16(1.0 + 1.5 / 256.0)), 1.0 + 2.0 / 256.0);
    }

    /// AMX product against the same bf16-rounded operands summed in f64, odd shapes.
    #[test]
    #[ignore = "needs AMX: .ci/run runs it with --ignored where the CPU has amx_tile"]
    fn amx_product_matches_rounded_operands() {
        assert!(amx_available(), "this CPU has no AMX");
        for (rows, k, n, ldx, ldy) in [
            (1, 1, 1, 1, 1),
            (17, 33, 45, 40, 50),
            (32, 64, 32, 64, 32),
            (50, 192, 70, 192, 70),
            (110, 300, 96, 301, 97),
            (16, 2048, 33, 2048, 33),
        ] {
            let x: Vec<f32> = (0..rows * ldx)
                .map(|i| ((i * 7919) % 997) as f32 / 498.0 - 1.0)
                .collect();
            let w: Vec<f32> = (0..k * n).map(|i| ((i * 104_729) % 991) as f32 / 495.0 - 1.0).collect();
            let b: Vec<f32> = (0..n).map(|j| j as f32 * 0.01).collect();
            let packed = PackedBf16::new(&w, k, n);
            let mut y = vec![f32::NAN; rows * ldy];
            matmul_bias(Lhs::new(&x, rows, ldx), &packed, &b, Out::new(&mut y, ldy));
            for r in 0..rows {
                for j in 0..ldy {
                    let got = y[r * ldy + j];
                    if j >= n {
                        assert!(got.is_nan(), "wrote past row end at ({r}, {j})");
                        continue;
                    }
                    let want: f64 = (0..k)
                        .map(|t| from_bf16(to_bf16(x[r * ldx + t])) as f64 * from_bf16(to_bf16(w[t * n + j])) as f64)
                        .sum::<f64>()
                        + b[j] as f64;
                    assert!(
                        (got as f64 - want).abs() < 1e-4 * (k as f64).sqrt(),
                        "[{rows}x{k}x{n}] ({r}, {j}): {got} vs {want}"
                    );
                }
            }
        }
    }

    /// Column and k ranges (an MLP blocked by hidden units) compose to the whole bf16 product.
    #[test]
    #[ignore = "needs AMX: .ci/run runs it with --ignored where the CPU has amx_tile"]
    fn amx_ranges_compose_to_the_whole_product() {
        assert!(amx_available(), "this CPU has no AMX");
        let (rows, k, n) = (37, 200, 70);
        let x: Vec<f32> = (0..rows * k).map(|i| ((i * 7919) % 997) as f32 / 498.0 - 1.0).collect();
        let w: Vec<f32> = (0..k * n).map(|i| ((i * 104_729) % 991) as f32 / 495.0 - 1.0).collect();
        let b: Vec<f32> = (0..n).map(|j| j as f32 * 0.01).collect();
        let packed = PackedBf16::new(&w, k, n);
        let mut whole = vec![0f32; rows * n];
        matmul_bias(Lhs::new(&x, rows, k), &packed, &b, Out::new(&mut whole, n));
        let part = |cols: std::ops::Range<usize>, ks: std::ops::Range<usize>, start| Part {
            cols,
            ks,
            start,
            act: None,
            then: crate::kernel::Then::NONE,
        };
        let mut cols = vec![f32::NAN; rows * n];
        let lhs = Lhs::new(&x, rows, k);
        matmul_part(
            lhs,
            &packed,
            &part(0..32, 0..k, Start::Bias(&b)),
            Out::new(&mut cols, n),
        );
        matmul_part(
            lhs,
            &packed,
            &part(32..n, 0..k, Start::Bias(&b)),
            Out::new(&mut cols[32..], n),
        );
        let mut ks = vec![f32::NAN; rows * n];
        matmul_part(lhs, &packed, &part(0..n, 0..96, Start::Bias(&b)), Out::new(&mut ks, n));
        let tail = Lhs::new(&x[96..], rows, k);
        matmul_part(tail, &packed, &part(0..n, 96..k, Start::Add), Out::new(&mut ks, n));
        for r in 0..rows {
            for j in 0..n {
                let want = whole[r * n + j];
                assert!((cols[r * n + j] - want).abs() < 1e-4, "cols ({r}, {j})");
                assert!((ks[r * n + j] - want).abs() < 1e-3, "ks ({r}, {j})");
            }
        }
    }
}
