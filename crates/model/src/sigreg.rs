//! SIGReg (docs/model.md §2.5): an Epps-Pulley normality test on random 1-D projections of the latents.
//! It compares the empirical characteristic function of each projection with the standard
//! Gaussian's, exp(-t^2/2), on 17 knots in [0, 3], and is what keeps the JEPA from collapsing.

use burn::prelude::*;
use burn::tensor::{Distribution, TensorData};

/// Number of knots t_k = linspace(0, 3, 17).
pub const KNOTS: usize = 17;
/// Upper end of the knot range.
pub const T_MAX: f64 = 3.0;

/// Fresh random directions A ~ N(0, 1) of shape [dim, count], each column scaled to unit L2
/// norm, on `device`. Always drawn from the CPU's generator (seed `Device::flex()`), so a run
/// on a GPU draws the same directions as on the CPU for the same seed; moving [D, K] floats
/// per step costs nothing beside the step.
pub fn random_projections(dim: usize, count: usize, device: &Device) -> Tensor<2> {
    let cpu = Device::flex();
    let a = Tensor::<2>::random([dim, count], Distribution::Normal(0.0, 1.0), &cpu);
    let norms = a.clone().powi_scalar(2).sum_dim(0).sqrt();
    Tensor::from_data((a / norms).into_data(), device)
}

/// Knots t_k and trapezoid weights w_k = [dt, 2dt, ..., 2dt, dt] * exp(-t_k^2 / 2), as f64.
pub fn knots_and_weights() -> ([f64; KNOTS], [f64; KNOTS]) {
    let dt = T_MAX / (KNOTS - 1) as f64;
    let mut t = [0.0; KNOTS];
    let mut w = [0.0; KNOTS];
    for k in 0..KNOTS {
        t[k] = dt * k as f64;
        let trapezoid = if k == 0 || k == KNOTS - 1 { dt } else { 2.0 * dt };
        w[k] = trapezoid * (-t[k] * t[k] / 2.0).exp();
    }
    (t, w)
}

/// SIGReg of latents `z` [T, B, D] along `projections` [D, K] (unit columns): for every time
/// step and projection, `B * sum_k w_k ((mean_b cos(t_k x) - phi(t_k))^2 + (mean_b sin(t_k x))^2)`,
/// averaged over T and K. Returns a one-element tensor.
pub fn sigreg(z: Tensor<3>, projections: Tensor<2>) -> Tensor<1> {
    let [t_steps, batch, dim] = z.dims();
    let [_, count] = projections.dims();
    let device = z.device();
    let (t, w) = knots_and_weights();
    let as_f32 = |v: [f64; KNOTS]| v.map(|x| x as f32).to_vec();
    let t = Tensor::<1>::from_data(TensorData::new(as_f32(t), [KNOTS]), &device);
    let w = Tensor::<1>::from_data(TensorData::new(as_f32(w), [KNOTS]), &device);
    let phi = (t.clone().powi_scalar(2) * -0.5).exp();

    let x = z.matmul(projections.reshape([1, dim, count])); // [T, B, K]
    let tx = x.unsqueeze_dim::<4>(3) * t.reshape([1, 1, 1, KNOTS]); // [T, B, K, 17]
    let cos_mean = tx.clone().cos().mean_dim(1); // [T, 1, K, 17]
    let sin_mean = tx.sin().mean_dim(1);
    let err = (cos_mean - phi.reshape([1, 1, 1, KNOTS])).powi_scalar(2) + sin_mean.powi_scalar(2);
    let stat = (err * w.reshape([1, 1, 1, KNOTS])).sum_dim(3) * batch as f64; // [T, 1, K, 1]
    stat.reshape([t_steps * count]).mean()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The statistic written out with plain f64 loops, straight from docs/model.md §2.5.
    fn by_hand(z: &[Vec<Vec<f64>>], a: &[Vec<f64>]) -> f64 {
        let (t, w) = knots_and_weights();
        let (steps, batch, count) = (z.len(), z[0].len(), a[0].len());
        let mut total = 0.0;
        for zt in z {
            for j in 0..count {
                let xs: Vec<f64> = zt
                    .iter()
                    .map(|row| row.iter().zip(a).map(|(v, ar)| v * ar[j]).sum())
                    .collect();
                let mut stat = 0.0;
                for k in 0..KNOTS {
                    let c = xs.iter().map(|x| (t[k] * x).cos()).sum::<f64>() / batch as f64;
                    let s = xs.iter().map(|x| (t[k] * x).sin()).sum::<f64>() / batch as f64;
                    let phi = (-t[k] * t[k] / 2.0).exp();
                    stat += w[k] * ((c - phi).powi(2) + s * s);
                }
                total += stat * batch as f64;
            }
        }
        total / (steps * count) as f64
    }

    fn tensor3(v: &[Vec<Vec<f64>>], dev: &Device) -> Tensor<3> {
        let flat: Vec<f32> = v.iter().flatten().flatten().map(|x| *x as f32).collect();
        Tensor::from_data(TensorData::new(flat, [v.len(), v[0].len(), v[0][0].len()]), dev)
    }

    #[test]
    fn weights_are_trapezoid_times_gaussian() {
        let (t, w) = knots_and_weights();
        assert_eq!(t[16], 3.0);
        assert!((w[0] - 3.0 / 16.0).abs() < 1e-15);
        assert!((w[8] - 2.0 * 3.0 / 16.0 * (-1.5f64 * 1.5 / 2.0).exp()).abs() < 1e-15);
    }

    #[test]
    fn matches_hand_computation() {
        let dev = Device::flex();
        // T=2, B=3, D=2 latents and two fixed unit projections.
        let z = vec![
            vec![vec![0.3, -1.2], vec![1.5, 0.4], vec![-0.7, 0.9]],
            vec![vec![2.0, 0.1], vec![-0.2, -0.5], vec![0.0, 1.1]],
        ];
        let s = 0.5f64.sqrt();
        let a = vec![vec![1.0, s], vec![0.0, -s]];
        let flat_a: Vec<f32> = a.iter().flatten().map(|x| *x as f32).collect();
        let proj = Tensor::<2>::from_data(TensorData::new(flat_a, [2, 2]), &dev);
        let got = sigreg(tensor3(&z, &dev), proj).into_scalar::<f32>() as f64;
        let want = by_hand(&z, &a);
        assert!((got - want).abs() < 1e-5 * want.max(1.0), "{got} vs {want}");
    }

    #[test]
    fn projections_have_unit_columns() {
        let dev = Device::flex();
        let a = random_projections(16, 32, &dev);
        let norms: Vec<f32> = a.powi_scalar(2).sum_dim(0).into_data().try_into_vec::<f32>().unwrap();
        assert!(norms.iter().all(|n| (n - 1.0).abs() < 1e-5));
    }

    #[test]
    fn small_for_gaussian_large_for_collapse_and_differentiable() {
        let dev = Device::flex().autodiff();
        dev.seed(7);
        let proj = random_projections(32, 256, &dev);
        let gauss = Tensor::<3>::random([2, 512, 32], Distribution::Normal(0.0, 1.0), &dev);
        let gauss_stat = sigreg(gauss, proj.clone()).into_scalar::<f32>();
        let collapsed = Tensor::<3>::random([2, 512, 32], Distribution::Normal(0.0, 0.01), &dev) + 1.0;
        let collapsed_stat = sigreg(collapsed, proj.clone()).into_scalar::<f32>();
        // For N(0, 1) samples E[stat] = sum_k w_k (1 - phi(t_k)^2) ~ 1.05, whatever B is.
        assert!(gauss_stat < 1.5, "gaussian {gauss_stat}");
        assert!(collapsed_stat > 50.0 * gauss_stat, "collapsed {collapsed_stat}");

        let z = Tensor::<3>::random([1, 64, 32], Distribution::Normal(0.0, 0.1), &dev).require_grad();
        let grads = sigreg(z.clone(), proj).backward();
        let g = z.grad(&grads).expect("sigreg gradient");
        assert!(g.abs().sum().into_scalar::<f32>() > 0.0);
    }
}
