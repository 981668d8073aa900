use fastlewm_model::WorldModel;

use crate::commands::train::model_config;

#[derive(clap::Args)]
pub struct Args {
    #[arg(long, default_value = "lewm")]
    model: String,
    #[arg(long, default_value = "full")]
    variant: String,
    #[arg(long, default_value = "paper")]
    preset: String,
    #[arg(long, default_value_t = 2)]
    action_dim: usize,
}

/// Prints the parameter count per module and in total, as JSON.
pub fn run(a: Args) -> anyhow::Result<()> {
    let config = model_config(&a.model, &a.variant, &a.preset, a.action_dim)?;
    let model = WorldModel::new(&config, &fastlewm_train::cpu_device())?;
    let counts = model.parameter_counts();
    let json = serde_json::json!({
        "model": a.model,
        "variant": a.variant,
        "preset": a.preset,
        "action_dim": a.action_dim,
        "parameters": counts.parts,
        "total": counts.total,
    });
    println!("{}", serde_json::to_string_pretty(&json)?);
    Ok(())
}
