//! Walking a module's trainable parameters by name: counts per part (docs/model.md §2.3 gives the exact
//! LeWM numbers) and per-parameter gradient norms (to prove every parameter learns).
//! BatchNorm running statistics are buffers, not parameters, and are skipped.

use std::collections::BTreeMap;

use burn::module::{ModuleVisitor, Param};
use burn::prelude::*;
use burn::tensor::Gradients;

/// Names of the buffers burn stores as float tensors next to the parameters.
const BUFFERS: [&str; 2] = ["running_mean", "running_var"];

/// Collects path, size and (optionally) gradient magnitude of every trainable parameter.
struct ParamVisitor<'a> {
    path: Vec<String>,
    grads: Option<&'a Gradients>,
    out: Vec<ParamInfo>,
}

/// A trainable parameter as seen by [`trainable_parameters`].
#[derive(Clone, Debug)]
pub struct ParamInfo {
    pub path: String,
    pub elements: usize,
    /// Sum of |gradient| (None: no gradients given, or the parameter has none).
    pub grad_abs_sum: Option<f64>,
}

impl ModuleVisitor for ParamVisitor<'_> {
    fn enter_module(&mut self, name: &str, _container_type: &str) {
        self.path.push(name.to_string());
    }

    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.path.pop();
    }

    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if self.path.last().is_some_and(|leaf| BUFFERS.contains(&leaf.as_str())) {
            return;
        }
        let grad_abs_sum = self
            .grads
            .and_then(|g| param.val().grad(g).map(|t| t.abs().sum().into_scalar::<f32>() as f64));
        self.out.push(ParamInfo {
            path: self.path.join("."),
            elements: param.lazy_shape().num_elements(),
            grad_abs_sum,
        });
    }
}

/// All trainable parameters of `module` (paths relative to it), with gradient magnitudes when
/// `grads` is given.
pub fn trainable_parameters<M: Module>(module: &M, grads: Option<&Gradients>) -> Vec<ParamInfo> {
    let mut visitor = ParamVisitor {
        path: Vec::new(),
        grads,
        out: Vec::new(),
    };
    module.visit(&mut visitor);
    visitor.out
}

/// Number of trainable parameters of `module` (running statistics excluded).
pub fn count_trainable<M: Module>(module: &M) -> usize {
    trainable_parameters(module, None).iter().map(|p| p.elements).sum()
}

/// Parameter counts per named part of a world model, plus their total.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct ParameterCounts {
    pub parts: BTreeMap<String, usize>,
    pub total: usize,
}

impl ParameterCounts {
    pub fn from_parts(parts: impl IntoIterator<Item = (String, usize)>) -> Self {
        let parts: BTreeMap<String, usize> = parts.into_iter().collect();
        let total = parts.values().sum();
        Self { parts, total }
    }

    pub fn get(&self, part: &str) -> Option<usize> {
        self.parts.get(part).copied()
    }
}

impl std::fmt::Display for ParameterCounts {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        for (name, n) in &self.parts {
            writeln!(f, "{name:>16} {n:>12}")?;
        }
        write!(f, "{:>16} {:>12}", "total", self.total)
    }
}

/// Finds the first parameter or buffer holding a NaN or an infinity.
struct NonFinite {
    path: Vec<String>,
    found: Option<String>,
}

impl ModuleVisitor for NonFinite {
    fn enter_module(&mut self, name: &str, _container_type: &str) {
        self.path.push(name.to_string());
    }

    fn exit_module(&mut self, _name: &str, _container_type: &str) {
        self.path.pop();
    }

    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if self.found.is_none() {
            let v = param.val();
            let bad = v.clone().is_nan().any().into_scalar::<bool>() || v.is_inf().any().into_scalar::<bool>();
            if bad {
                self.found = Some(self.path.join("."));
            }
        }
    }
}

/// The path of the first float tensor of `module` (parameters and BatchNorm statistics) that
/// holds a NaN or an infinity, if any.
pub fn first_non_finite<M: Module>(module: &M) -> Option<String> {
    let mut visitor = NonFinite {
        path: Vec::new(),
        found: None,
    };
    module.visit(&mut visitor);
    visitor.found
}
