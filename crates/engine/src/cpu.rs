//! The instruction set the engine's kernels run, chosen once per process by one check.
//!
//! Every wide body in this crate (the product kernel, GELU/SiLU, the LayerNorms, attention) is
//! compiled with a subset of [`WIDE_FEATURES`] (a test reads every `target_feature` of the
//! crate's sources to hold that), so the one check below covers all of them: a CPU with
//! AVX-512F but without VL (or DQ) runs the portable bodies everywhere, never a body built for
//! an instruction it lacks. `FASTLEWM_ISA=portable` forces the portable bodies (CI runs the
//! engine's equivalence tests both ways); `auto` or no value picks the widest the CPU has; any
//! other value stops the process with a one-line message rather than run a path nobody asked
//! for.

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
    *ISA.get_or_init(|| match choice(std::env::var("FASTLEWM_ISA").ok().as_deref()) {
        Ok(Some(isa)) => isa,
        Ok(None) => detect(),
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(2);
        }
    })
}

/// What a `FASTLEWM_ISA` value asks for: a forced ISA, the CPU's widest (None), or an error.
fn choice(value: Option<&str>) -> Result<Option<Isa>, String> {
    match value.map(str::to_ascii_lowercase).as_deref() {
        None | Some("") | Some("auto") => Ok(None),
        Some("portable") => Ok(Some(Isa::Portable)),
        Some(other) => Err(format!("FASTLEWM_ISA={other}: expected portable or auto")),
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
        assert_eq!(choice(None), Ok(None));
        assert_eq!(choice(Some("AUTO")), Ok(None));
        assert_eq!(choice(Some("Portable")), Ok(Some(Isa::Portable)));
        assert!(choice(Some("scalar")).unwrap_err().contains("FASTLEWM_ISA=scalar"));
    }

    /// Every `target_feature` any body of the crate is compiled with is one the check covers:
    /// a body needing more would run on CPUs that lack it.
    #[test]
    fn every_wide_body_is_covered_by_the_one_check() {
        let sources = [
            ("kernel.rs", include_str!("kernel.rs")),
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
        let allowed: Vec<&str> = WIDE_FEATURES.split(',').collect();
        let key = concat!("target_feature(enable = ", "\"");
        let mut seen = 0;
        for (file, text) in sources {
            for (at, _) in text.match_indices(key) {
                let rest = &text[at + key.len()..];
                let features = &rest[..rest.find('"').expect("closing quote")];
                for f in features.split(',') {
                    assert!(
                        allowed.contains(&f),
                        "{file}: target feature {f} is not in WIDE_FEATURES"
                    );
                }
                seen += 1;
            }
        }
        assert!(seen >= 8, "found only {seen} wide bodies: the scan no longer sees them");
    }
}
