//! The instruction set the engine's kernels run, chosen once per process by one check.
//!
//! Three levels, each a complete set of bodies (the product kernel, GELU/SiLU, the LayerNorms,
//! attention): AVX-512 (F, DQ, VL with AVX2 and FMA: Skylake-SP and later Xeons, Zen 4), AVX2
//! with FMA (Haswell and later, Zen 1-3: the 256-bit kernel of `kernel::avx2`) and portable
//! Rust. Every AVX-512 body is compiled with a subset of [`WIDE_FEATURES`] and every AVX2 body
//! with a subset of [`AVX2_FEATURES`] (a test reads every `target_feature` of the crate's
//! sources to hold that), so the one check below covers all of them: a CPU with AVX-512F but
//! without VL (or DQ) runs the AVX2 bodies (or the portable ones without AVX2 and FMA), never a
//! body built for an instruction it lacks.
//! `FASTLEWM_ISA=portable` or `avx2` forces a narrower level (CI runs the engine's equivalence
//! tests at each level the machine has); `auto` or no value picks the widest the CPU has; a
//! level the CPU lacks, or any other value, stops the process with a one-line message rather
//! than run a path nobody asked for.

use std::sync::OnceLock;

/// The target features the wide bodies are compiled with, all of which the CPU must have.
pub const WIDE_FEATURES: &str = "avx512f,avx512dq,avx512vl,avx2,fma";
/// The target features the AVX2 bodies are compiled with.
pub const AVX2_FEATURES: &str = "avx2,fma";

/// Which bodies the kernels run, narrowest first (so `a <= b` reads "a runs wherever b does").
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Isa {
    /// Plain Rust, any CPU.
    Portable,
    /// AVX2 with FMA: 256-bit vectors.
    Avx2,
    /// AVX-512 (F, DQ, VL) with AVX2 and FMA.
    Avx512,
}

impl Isa {
    pub fn name(self) -> &'static str {
        match self {
            Isa::Avx512 => "avx512",
            Isa::Avx2 => "avx2",
            Isa::Portable => "portable",
        }
    }
}

/// The instruction set in use, decided on first call.
pub fn isa() -> Isa {
    static ISA: OnceLock<Isa> = OnceLock::new();
    *ISA.get_or_init(|| match requested() {
        Ok(isa) => isa,
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(2);
        }
    })
}

/// The level `FASTLEWM_ISA` asks for (the CPU's widest without it), or why it cannot be had:
/// what [`isa`] will use, for callers that must report the error instead of exiting (the
/// Python module).
pub fn requested() -> Result<Isa, String> {
    choice(std::env::var("FASTLEWM_ISA").ok().as_deref()).and_then(available)
}

/// What a `FASTLEWM_ISA` value asks for: a forced ISA, the CPU's widest (None), or an error.
fn choice(value: Option<&str>) -> Result<Option<Isa>, String> {
    match value.map(str::to_ascii_lowercase).as_deref() {
        None | Some("") | Some("auto") => Ok(None),
        Some("portable") => Ok(Some(Isa::Portable)),
        Some("avx2") => Ok(Some(Isa::Avx2)),
        Some("avx512") => Ok(Some(Isa::Avx512)),
        Some(other) => Err(format!("FASTLEWM_ISA={other}: expected portable, avx2, avx512 or auto")),
    }
}

/// The level to run for a choice: the CPU's widest, or the forced one if the CPU has it.
fn available(wanted: Option<Isa>) -> Result<Isa, String> {
    let widest = detect();
    match wanted {
        None => Ok(widest),
        Some(isa) if isa <= widest => Ok(isa),
        Some(isa) => Err(format!(
            "FASTLEWM_ISA={}: this CPU's widest level is {}",
            isa.name(),
            widest.name()
        )),
    }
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
        if std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma") {
            return Isa::Avx2;
        }
    }
    Isa::Portable
}

/// Whether the AVX-512 bodies run (the hot paths' branch: a cached load).
#[inline]
pub(crate) fn wide() -> bool {
    isa() == Isa::Avx512
}

/// Whether the AVX2 bodies may run: at the AVX2 level, and at AVX-512 for the bodies that
/// have no 512-bit version.
#[inline]
pub(crate) fn avx2() -> bool {
    isa() >= Isa::Avx2
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_choice_follows_the_cpu_and_the_switch() {
        match choice(std::env::var("FASTLEWM_ISA").ok().as_deref()) {
            Ok(Some(forced)) => assert_eq!(isa(), forced),
            _ => assert_eq!(isa(), detect()),
        }
        assert_eq!(choice(None), Ok(None));
        assert_eq!(choice(Some("AUTO")), Ok(None));
        assert_eq!(choice(Some("Portable")), Ok(Some(Isa::Portable)));
        assert_eq!(choice(Some("avx2")), Ok(Some(Isa::Avx2)));
        assert!(choice(Some("scalar")).unwrap_err().contains("FASTLEWM_ISA=scalar"));
        assert_eq!(available(None), Ok(detect()));
        assert_eq!(available(Some(Isa::Portable)), Ok(Isa::Portable));
        if detect() < Isa::Avx512 {
            let e = available(Some(Isa::Avx512)).unwrap_err();
            assert!(e.contains("FASTLEWM_ISA=avx512") && e.contains(detect().name()), "{e}");
        }
    }

    /// Every `target_feature` any body of the crate is compiled with is one the check covers:
    /// a body needing more would run on CPUs that lack it. A body with any AVX-512 feature runs
    /// only at that level; any other must stay within AVX2 and FMA.
    #[test]
    fn every_wide_body_is_covered_by_the_one_check() {
        let sources = [
            ("kernel.rs", include_str!("kernel.rs")),
            ("kernel/avx512.rs", include_str!("kernel/avx512.rs")),
            ("kernel/avx2.rs", include_str!("kernel/avx2.rs")),
            ("kernel/prefetch.rs", include_str!("kernel/prefetch.rs")),
            ("gelu.rs", include_str!("gelu.rs")),
            ("norm.rs", include_str!("norm.rs")),
            ("attention.rs", include_str!("attention.rs")),
            ("bf16.rs", include_str!("bf16.rs")),
            ("gemm.rs", include_str!("gemm.rs")),
            ("packed.rs", include_str!("packed.rs")),
            ("transformer.rs", include_str!("transformer.rs")),
            ("vit.rs", include_str!("vit.rs")),
            ("lewm.rs", include_str!("lewm.rs")),
            ("fast_lewm.rs", include_str!("fast_lewm.rs")),
            ("predictor.rs", include_str!("predictor.rs")),
        ];
        let wide: Vec<&str> = WIDE_FEATURES.split(',').collect();
        let avx2: Vec<&str> = AVX2_FEATURES.split(',').collect();
        let key = concat!("target_feature(enable = ", "\"");
        let (mut seen_wide, mut seen_avx2) = (0, 0);
        for (file, text) in sources {
            for (at, _) in text.match_indices(key) {
                let rest = &text[at + key.len()..];
                let features = &rest[..rest.find('"').expect("closing quote")];
                let (allowed, set) = if features.contains("avx512") {
                    seen_wide += 1;
                    (&wide, "WIDE_FEATURES")
                } else {
                    seen_avx2 += 1;
                    (&avx2, "AVX2_FEATURES")
                };
                for f in features.split(',') {
                    assert!(allowed.contains(&f), "{file}: target feature {f} is not in {set}");
                }
            }
        }
        assert!(
            seen_wide >= 8,
            "found only {seen_wide} AVX-512 bodies: the scan no longer sees them"
        );
        assert!(
            seen_avx2 >= 8,
            "found only {seen_avx2} AVX2 bodies: the scan no longer sees them"
        );
    }
}
