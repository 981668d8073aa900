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
    /// burn's own forward on the flex backend (the reference).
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

/// Wraps a burn model (plain device, eval mode) in the chosen engine. bf16 is the fused
/// engine's alone (and needs AMX); asking it of burn is an error.
pub fn planning_model(
    model: WorldModel,
    kind: EngineKind,
    precision: Precision,
) -> Result<Box<dyn PlanningModel>, EngineError> {
    Ok(match kind {
        EngineKind::Fused => Box::new(Engine::from_model(&model)?.with_precision(precision)?),
        EngineKind::Burn if precision == Precision::Bf16 => {
            return Err(EngineError::Unsupported(
                "--precision bf16: only the fused engine has a bf16 path (not --engine burn)",
            ));
        }
        EngineKind::Burn => Box::new(BurnPlanning::new(model, Device::flex())),
    })
}

/// [`planning_model`] that can also give terminal-cost gradients (gradient planning): burn's
/// path has them; the fused engine gets a frozen burn copy of the same weights for them.
pub fn planning_model_with_gradients(
    model: WorldModel,
    kind: EngineKind,
    precision: Precision,
) -> Result<Box<dyn PlanningModel>, EngineError> {
    Ok(match kind {
        EngineKind::Fused => {
            let grad = BurnPlanning::new(model.clone(), Device::flex());
            Box::new(WithGradients::new(planning_model(model, kind, precision)?, grad))
        }
        EngineKind::Burn => planning_model(model, kind, precision)?,
    })
}
