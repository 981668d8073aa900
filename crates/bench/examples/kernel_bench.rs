//! GFLOP/s of the packed-weight kernel against the `gemm` crate (the engine's previous path,
//! which packs the weights on every call) and the bf16 AMX kernel, on the dynamics' product
//! shapes, one thread, interleaved, best of many repeats (and our kernel's median: on a shared
//! host the two part when a neighbour takes the core), weights cycled through copies so they
//! come from L3 as in a plan.
//!
//! `cargo run --release -p fastlewm-bench --example kernel_bench -- [repeats]`

use std::time::Instant;

use fastlewm_bench::stats::median;
use fastlewm_engine::bf16::PackedBf16;
use fastlewm_engine::kernel::{Lhs, Out, Then, matmul_bias};
use fastlewm_engine::packed::PackedMatrix;

fn gemm_crate(x: &[f32], rows: usize, k: usize, w: &[f32], n: usize, b: &[f32], y: &mut [f32]) {
    for r in 0..rows {
        y[r * n..(r + 1) * n].copy_from_slice(b);
    }
    // SAFETY: x [rows, k], w [k, n], y [rows, n], all dense row-major.
    unsafe {
        gemm::gemm(
            rows,
            n,
            k,
            y.as_mut_ptr(),
            1,
            n as isize,
            true,
            x.as_ptr(),
            1,
            k as isize,
            w.as_ptr(),
            1,
            n as isize,
            1.0f32,
            1.0f32,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

/// Weight copies cycled through (see above).
const COPIES: usize = 8;

/// The fastest repeat: on a shared machine the least disturbed one.
fn best(v: &[f64]) -> f64 {
    v.iter().copied().fold(f64::INFINITY, f64::min)
}

fn main() {
    let repeats: usize = std::env::args().nth(1).map_or(200, |s| s.parse().unwrap());
    // (rows, k, n): 64-row predictor fc1 / fc2, modulation fc1 / fc2, prefix qkv and out
    // projection, and the blocked MLP's two part products at a task's 150 predictor rows.
    let shapes = [
        (64, 192, 2048),
        (64, 2048, 192),
        (64, 192, 768),
        (64, 768, 576),
        (110, 192, 576),
        (110, 768, 192),
        (150, 192, 256),
        (150, 256, 192),
    ];
    let mut total = (0.0, 0.0, 0.0);
    for (rows, k, n) in shapes {
        let x: Vec<f32> = (0..rows * k).map(|i| ((i * 7919) % 1000) as f32 * 1e-3 - 0.5).collect();
        let w: Vec<f32> = (0..k * n).map(|i| ((i * 104_729) % 1000) as f32 * 1e-3 - 0.5).collect();
        let b = vec![0.1f32; n];
        // Enough copies (> 2 MiB L2 each round) that the weights come from L3, as in a plan.
        let plain: Vec<Vec<f32>> = (0..COPIES).map(|_| w.clone()).collect();
        let copies: Vec<PackedMatrix> = (0..COPIES).map(|_| PackedMatrix::new(&w, k, n)).collect();
        let mut y = vec![0f32; rows * n];
        let amx = fastlewm_engine::bf16::amx_available();
        let bf: Vec<PackedBf16> = (0..if amx { COPIES } else { 0 })
            .map(|_| PackedBf16::new(&w, k, n))
            .collect();
        let (mut ours, mut theirs, mut amx_t) = (Vec::new(), Vec::new(), vec![f64::INFINITY]);
        for i in 0..repeats {
            let t = Instant::now();
            matmul_bias(
                Lhs::new(&x, rows, k),
                &copies[i % COPIES],
                &b,
                Out::new(&mut y, n),
                Then::NONE,
            );
            ours.push(t.elapsed().as_secs_f64());
            if amx {
                let t = Instant::now();
                fastlewm_engine::bf16::matmul_bias(Lhs::new(&x, rows, k), &bf[i % COPIES], &b, Out::new(&mut y, n));
                amx_t.push(t.elapsed().as_secs_f64());
            }
            let t = Instant::now();
            gemm_crate(&x, rows, k, &plain[i % COPIES], n, &b, &mut y);
            theirs.push(t.elapsed().as_secs_f64());
        }
        let flop = 2.0 * (rows * k * n) as f64;
        let (o, g, a) = (best(&ours), best(&theirs), best(&amx_t));
        total = (total.0 + flop, total.1 + o, total.2 + g);
        println!(
            "{rows:>4} x {k:>4} x {n:>4}: packed kernel {:6.1} GFLOP/s (median {:5.1}), gemm crate {:6.1} GFLOP/s \
             ({:.2}x), bf16 AMX {:6.1} GFLOP/s",
            flop / o / 1e9,
            flop / median(ours.iter().copied()) / 1e9,
            flop / g / 1e9,
            g / o,
            flop / a / 1e9
        );
    }
    println!(
        "all shapes: packed kernel {:.1} GFLOP/s, gemm crate {:.1} GFLOP/s (one core's fp32 peak 166.4)",
        total.0 / total.1 / 1e9,
        total.0 / total.2 / 1e9
    );
}
