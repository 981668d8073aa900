//! Learning-rate schedule of docs/model.md §2.6, per optimizer step: linear warmup from 0 over
//! `max(1, floor(0.01 * total))` steps, then cosine to 0 at `total`.

/// Warmup length for a run of `total` steps.
pub fn warmup_steps(total: u64) -> u64 {
    ((total as f64 * 0.01).floor() as u64).max(1)
}

/// Learning rate used for optimizer step `step` (0-based) of `total`.
pub fn learning_rate(base: f64, step: u64, total: u64) -> f64 {
    let warm = warmup_steps(total);
    if step < warm {
        return base * step as f64 / warm as f64;
    }
    let span = total.saturating_sub(warm).max(1) as f64;
    let progress = ((step - warm) as f64 / span).min(1.0);
    base * 0.5 * (1.0 + (std::f64::consts::PI * progress).cos())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn warmup_then_cosine_to_zero() {
        let (base, total) = (5e-5, 1000);
        assert_eq!(warmup_steps(total), 10);
        assert_eq!(warmup_steps(50), 1);
        assert_eq!(learning_rate(base, 0, total), 0.0);
        assert!((learning_rate(base, 5, total) - base / 2.0).abs() < 1e-15);
        assert!(
            (learning_rate(base, 10, total) - base).abs() < 1e-15,
            "end of warmup = peak"
        );
        assert!(
            (learning_rate(base, 505, total) - base / 2.0).abs() < 1e-12,
            "middle of the cosine"
        );
        assert!(learning_rate(base, 1000, total).abs() < 1e-15, "end = 0");
        assert!(learning_rate(base, 999, total) > 0.0);
        let lrs: Vec<f64> = (10..=1000).map(|s| learning_rate(base, s, total)).collect();
        assert!(lrs.windows(2).all(|w| w[1] <= w[0]));
    }
}
