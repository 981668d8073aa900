//! The instruction set the engine's kernels run, chosen once per process by one check.
//!
//! Every wide body in this crate (the product kernel, GELU/SiLU, the LayerNorms, attention) is
//! compiled with a subset of [`WIDE_FEATURES`], so the one check below covers all of them: a
//! CPU with AVX-512F but without VL (or DQ) runs the portable bodies everywhere, never a body
//! built for an instruction it lacks. `FASTLEWM_ISA=portable` forces the portable bodies (CI
//! runs the engine's equivalence tests both ways); any other value, or none, picks the widest
//! the CPU has.

use std::sync::OnceLock;

/// The target features the wide bodies are compiled with, all of which the CPU must have.
pub const WIDE_FEATURES: &str = "avx512f,avx512dq,avx512vl,avx2,fma";

/// Which bodies the kernels run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Isa {
    /// AVX-512 (F, DQ, VL) with AVX2 and FMA.
    Avx512,
    /// Plain Rust, any CPU.
    Portable,
}

impl Isa {
    pub fn name(self) -> &'static str {
        match self {
            Isa::Avx512 => "avx512",
            Isa::Portable => "portable",
        }
    }
}

/// The instruction set in use, decided on first call.
pub fn isa() -> Isa {
    static ISA: OnceLock<Isa> = OnceLock::new();
    *ISA.get_or_init(|| {
        if std::env::var("FASTLEWM_ISA").is_ok_and(|v| v.eq_ignore_ascii_case("portable")) {
            return Isa::Portable;
        }
        detect()
    })
}

/// The widest instruction set this CPU has, ignoring the environment.
pub fn detect() -> Isa {
    #[cfg(target_arch = "x86_64")]
    {
        let all = std::is_x86_feature_detected!("avx512f")
            && std::is_x86_feature_detected!("avx512dq")
            && std::is_x86_feature_detected!("avx512vl")
            && std::is_x86_feature_detected!("avx2")
            && std::is_x86_feature_detected!("fma");
        if all {
            return Isa::Avx512;
        }
    }
    Isa::Portable
}

/// Whether the AVX-512 bodies run (the hot paths' branch: a cached load).
#[inline]
pub(crate) fn wide() -> bool {
    isa() == Isa::Avx512
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_choice_follows_the_cpu_and_the_switch() {
        let forced = std::env::var("FASTLEWM_ISA").is_ok_and(|v| v.eq_ignore_ascii_case("portable"));
        if forced {
            assert_eq!(isa(), Isa::Portable);
        } else {
            assert_eq!(isa(), detect());
        }
        // Every feature named is one the check looks at.
        for f in WIDE_FEATURES.split(',') {
            assert!(["avx512f", "avx512dq", "avx512vl", "avx2", "fma"].contains(&f), "{f}");
        }
    }
}
