//! Randomised weights for tests and benchmarks: a fresh model is mostly zeros where AdaLN-zero
//! applies (the predictor is then the identity), which hides bugs and makes timing unreal.

use burn::module::{Module, ModuleMapper, Param};
use burn::prelude::*;
use burn::tensor::Distribution;
use fastlewm_model::WorldModel;

/// Redraws every float parameter and buffer: LayerNorm/BatchNorm gammas 1 + N(0, 0.1^2),
/// BatchNorm running variances U(0.5, 2), everything else (running means included) N(0, std^2).
struct Randomise {
    path: Vec<String>,
    std: f64,
}

impl ModuleMapper for Randomise {
    fn enter_module(&mut self, name: &str, _: &str) {
        self.path.push(name.to_string());
    }

    fn exit_module(&mut self, _: &str, _: &str) {
        self.path.pop();
    }

    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let leaf = self.path.last().cloned().unwrap_or_default();
        let std = self.std;
        param.map(|t| {
            let (shape, device) = (t.shape(), t.device());
            let dist = match leaf.as_str() {
                "gamma" => Distribution::Normal(1.0, 0.1),
                "running_var" => Distribution::Uniform(0.5, 2.0),
                _ => Distribution::Normal(0.0, std),
            };
            Tensor::random(shape, dist, &device)
        })
    }
}

/// `model` with every parameter redrawn from the device's RNG (seed the device first).
pub fn randomise(model: WorldModel, std: f64) -> WorldModel {
    model.map(&mut Randomise { path: Vec::new(), std })
}
