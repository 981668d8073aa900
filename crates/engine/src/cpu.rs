//! What this CPU can run, for the element-wise loops' wide builds (norms, attention).

/// AVX-512F with FMA, checked once (the detection macro caches it) and then a cached load.
#[cfg(target_arch = "x86_64")]
#[inline]
pub(crate) fn avx512_fma() -> bool {
    std::is_x86_feature_detected!("avx512f") && std::is_x86_feature_detected!("fma")
}
