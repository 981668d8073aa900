//! What the benchmarks know about the machine: its measured fp32 peak (the "% of peak"
//! columns divide by it), the load average, and the progress line of interleaved rounds.

use std::sync::OnceLock;
use std::time::Instant;

/// Independent FMA chains per thread: enough to cover two FMA ports x 4-cycle latency.
const CHAINS: usize = 12;
/// Loop trips per timing: ~0.1-0.3 s of FMAs on a current core.
const TRIPS: usize = 20_000_000;

/// The machine's fp32 FMA peak in GFLOP/s, measured once per process: every hardware thread
/// runs [`CHAINS`] independent vector FMA chains at the widest width the CPU has (AVX-512,
/// else AVX2+FMA, else scalar), best of three. It is the clock the CPU really holds under a
/// full vector load, not a data-sheet figure.
pub fn fp32_peak_gflops() -> f64 {
    static PEAK: OnceLock<f64> = OnceLock::new();
    *PEAK.get_or_init(|| {
        let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
        (0..3).map(|_| all_threads(threads)).fold(0.0, f64::max)
    })
}

/// One timing on `threads` threads at once; GFLOP/s of them together.
fn all_threads(threads: usize) -> f64 {
    let t0 = Instant::now();
    let flops: f64 = std::thread::scope(|s| {
        let handles: Vec<_> = (0..threads).map(|i| s.spawn(move || fma_chains(i as f32))).collect();
        handles.into_iter().map(|h| h.join().expect("peak thread")).sum()
    });
    flops / t0.elapsed().as_secs_f64() / 1e9
}

/// Runs the chains on this thread; returns the FLOPs done (2 per lane per FMA).
fn fma_chains(seed: f32) -> f64 {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has AVX-512F (checked just above).
            return unsafe { x86::chains_512(seed) };
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            // SAFETY: the CPU has AVX2 and FMA (checked just above).
            return unsafe { x86::chains_256(seed) };
        }
    }
    let mut acc = [seed; CHAINS];
    for _ in 0..TRIPS / 4 {
        for a in &mut acc {
            *a = a.mul_add(0.999_999, 1e-7);
        }
    }
    std::hint::black_box(acc);
    (TRIPS / 4 * CHAINS * 2) as f64
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::*;

    use super::{CHAINS, TRIPS};

    #[target_feature(enable = "avx512f")]
    pub unsafe fn chains_512(seed: f32) -> f64 {
        let (m, c) = (_mm512_set1_ps(0.999_999), _mm512_set1_ps(1e-7));
        let mut acc = [_mm512_set1_ps(seed); CHAINS];
        for _ in 0..TRIPS {
            for a in &mut acc {
                *a = _mm512_fmadd_ps(*a, m, c);
            }
        }
        std::hint::black_box(acc);
        (TRIPS * CHAINS * 16 * 2) as f64
    }

    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn chains_256(seed: f32) -> f64 {
        let (m, c) = (_mm256_set1_ps(0.999_999), _mm256_set1_ps(1e-7));
        let mut acc = [_mm256_set1_ps(seed); CHAINS];
        for _ in 0..TRIPS {
            for a in &mut acc {
                *a = _mm256_fmadd_ps(*a, m, c);
            }
        }
        std::hint::black_box(acc);
        (TRIPS * CHAINS * 8 * 2) as f64
    }
}

/// The 1-, 5- and 15-minute load averages, or "unknown".
pub fn loadavg() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "unknown".into())
}

/// The progress line of an interleaved side-by-side round (round 0 is the untimed warm-up).
pub fn announce_round(round: usize, repeats: usize) {
    let warm_up = if round == 0 {
        " (warm-up; compiles torch.compile)"
    } else {
        ""
    };
    eprintln!("round {round} of {repeats}{warm_up}");
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_measured_peak_is_a_plausible_rate() {
        let one = super::fma_chains(1.0) / 1e9;
        assert!(one > 0.0);
        let peak = super::fp32_peak_gflops();
        // Anything from a slow scalar core to a many-core AVX-512 server.
        assert!(peak.is_finite() && (0.5..1e5).contains(&peak), "peak {peak}");
    }
}
