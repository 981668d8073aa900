//! Choosing the inference path a planner runs on: the fused CPU engine (fp32, or bf16 on AMX)
//! or burn's own forward, all behind [`PlanningModel`].

use burn::prelude::Device;
use fastlewm_infer::PlanningModel;
use fastlewm_model::{BurnPlanning, WorldModel};

use crate::bf16::Precision;
use crate::engine::Engine;
use crate::error::EngineError;
use crate::gradients::WithGradients;

/// Which implementation runs the model (`--engine`); the number format is [`Precision`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum EngineKind {
    /// The fused CPU engine (this crate).
    Fused,
    /// burn's own forward (the reference on the CPU; the path on a GPU).
    Burn,
}

impl EngineKind {
    /// The name reports give this engine at `precision`.
    pub fn name(self, precision: Precision) -> &'static str {
        match (self, precision) {
            (EngineKind::Fused, Precision::F32) => "fastlewm",
            (EngineKind::Fused, Precision::Bf16) => "fastlewm-bf16",
            (EngineKind::Burn, _) => "burn",
        }
    }
}

impl std::str::FromStr for EngineKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "fused" => Ok(EngineKind::Fused),
            "burn" => Ok(EngineKind::Burn),
            other => Err(format!("unknown engine {other:?} (known: fused, burn)")),
        }
    }
}

impl std::str::FromStr for Precision {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "fp32" | "f32" => Ok(Precision::F32),
            "bf16" => Ok(Precision::Bf16),
            other => Err(format!("unknown precision {other:?} (known: fp32, bf16)")),
        }
    }
}

/// Wraps a burn model (loaded on the CPU, eval mode) in the chosen engine; burn's forward runs
/// on `device` (the model is moved there), the fused engine on the CPU only. bf16 is the fused
/// engine's alone (and needs AMX); asking it of burn is an error.
pub fn planning_model(
    model: WorldModel,
    kind: EngineKind,
    precision: Precision,
    device: &Device,
) -> Result<Box<dyn PlanningModel>, EngineError> {
    let on_cpu = *device == Device::flex();
    Ok(match kind {
        EngineKind::Fused if !on_cpu => {
            return Err(EngineError::Unsupported(
                "--engine fused runs on the CPU only: use --engine burn (the default off the CPU) with --device wgpu",
            ));
        }
        EngineKind::Fused => Box::new(Engine::from_model(&model)?.with_precision(precision)?),
        EngineKind::Burn if precision == Precision::Bf16 => {
            return Err(EngineError::Unsupported(
                "--precision bf16: only the fused engine has a bf16 path (not --engine burn)",
            ));
        }
        EngineKind::Burn if on_cpu => Box::new(BurnPlanning::new(model, device.clone())),
        EngineKind::Burn => {
            let moved = model.on_device(device).map_err(|e| EngineError::Model(e.to_string()))?;
            Box::new(BurnPlanning::new(moved, device.clone()))
        }
    })
}

/// [`planning_model`] that can also give terminal-cost gradients (gradient planning): burn's
/// path has them; the fused engine gets a frozen burn copy of the same weights for them.
pub fn planning_model_with_gradients(
    model: WorldModel,
    kind: EngineKind,
    precision: Precision,
    device: &Device,
) -> Result<Box<dyn PlanningModel>, EngineError> {
    Ok(match kind {
        EngineKind::Fused => {
            let plain = planning_model(model.clone(), kind, precision, device)?;
            Box::new(WithGradients::new(plain, BurnPlanning::new(model, Device::flex())))
        }
        EngineKind::Burn => planning_model(model, kind, precision, device)?,
    })
}
