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
    /// Also list the graphics adapters `--device wgpu:N` can name (the `wgpu` build).
    #[arg(long)]
    devices: bool,
}

/// Prints the parameter count per module and in total, and the backends this binary has, as
/// JSON.
pub fn run(a: Args) -> anyhow::Result<()> {
    let config = model_config(&a.model, &a.variant, &a.preset, a.action_dim)?;
    let model = WorldModel::new(&config, &fastlewm_train::cpu_device())?;
    let counts = model.parameter_counts();
    let mut json = serde_json::json!({
        "model": a.model,
        "variant": a.variant,
        "preset": a.preset,
        "action_dim": a.action_dim,
        "parameters": counts.parts,
        "total": counts.total,
        "backends": fastlewm_model::device::backends(),
    });
    if a.devices {
        let adapters: Vec<String> = fastlewm_model::device::adapters()
            .iter()
            .enumerate()
            .map(|(i, d)| format!("wgpu:{i}: {d}"))
            .collect();
        json["adapters"] = serde_json::json!(adapters);
    }
    println!("{}", serde_json::to_string_pretty(&json)?);
    Ok(())
}
