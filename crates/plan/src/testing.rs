//! Known costs the optimisers' tests minimise, in the batched form the planner calls.

/// Sum of squared distances to `target`: convex, minimum 0 at `target`.
pub fn quadratic(target: &[f32]) -> impl FnMut(&[f32], usize) -> Vec<f32> + '_ {
    move |c, n| {
        let d = target.len();
        (0..n)
            .map(|i| {
                c[i * d..(i + 1) * d]
                    .iter()
                    .zip(target)
                    .map(|(x, t)| (x - t).powi(2))
                    .sum()
            })
            .collect()
    }
}

/// Two wells per coordinate, over `dim` coordinates: a wide shallow one at -1 (cost 0.5) and
/// the narrower global minimum at 1.5 (cost 0), both a unit's distance or more from the start
/// at 0, where the shallow well's slope is the gentler pull.
pub fn two_wells(dim: usize) -> impl FnMut(&[f32], usize) -> Vec<f32> {
    move |c, n| {
        (0..n)
            .map(|i| {
                c[i * dim..(i + 1) * dim]
                    .iter()
                    .map(|x| ((x + 1.0).powi(2) + 0.5).min(2.0 * (x - 1.5).powi(2)))
                    .sum()
            })
            .collect()
    }
}
