//! Time SIGReg forward + backward for a training batch's latents.
//!
//! `cargo run --release -p fastlewm-bench --example sigreg_time -- [T] [B] [K]`

use std::time::Instant;

use burn::prelude::*;
use burn::tensor::Distribution;
use fastlewm_model::sigreg::{random_projections, sigreg};

fn main() {
    let args: Vec<usize> = std::env::args().skip(1).map(|s| s.parse().unwrap()).collect();
    let (t, b, k) = (
        *args.first().unwrap_or(&6),
        *args.get(1).unwrap_or(&128),
        *args.get(2).unwrap_or(&1024),
    );
    let device = Device::flex().autodiff();
    device.seed(0);
    for _ in 0..3 {
        let z = Tensor::<3>::random([t, b, 192], Distribution::Normal(0.0, 1.0), &device).require_grad();
        let start = Instant::now();
        let loss = sigreg(z.clone(), random_projections(192, k, &device));
        let grads = loss.backward();
        let g = z.grad(&grads).unwrap().sum().into_scalar::<f32>();
        println!("T={t} B={b} K={k}: {:.3} s ({g:.3e})", start.elapsed().as_secs_f64());
    }
}
