//! Full CEM plans (300 x 30, H = 5, Two-Room frames) through the fused engine for LeWM and
//! Fast-LeWM at a preset, on freshly initialised and then randomised weights (so AdaLN-zero does
//! not make the work trivial): median dynamics and total time per plan over the repeats, the
//! FLOPs per CEM iteration from the shapes, achieved GFLOP/s, and the LeWM / Fast-LeWM ratio.
//!
//! `cargo run --release -p fastlewm-bench --example plan_time -- [preset] [repeats]`

use burn::prelude::*;
use fastlewm_bench::time_plan;
use fastlewm_data::ActionStats;
use fastlewm_engine::{Engine, plan_dynamics_flops, randomise};
use fastlewm_model::{ModelConfig, ModelKind, WorldModel};
use fastlewm_plan::{CemConfig, Planner};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let preset = args.first().map_or("tiny", String::as_str);
    let repeats: usize = args.get(1).map_or(Ok(3), |s| s.parse())?;
    let a = 2;
    let cem = CemConfig::default();
    println!(
        "preset {preset}, CEM {} x {} (H = {}), {} rayon threads, {repeats} repeats after 1 warm-up",
        cem.samples,
        cem.iterations,
        cem.horizon,
        rayon::current_num_threads()
    );
    let mut medians = Vec::new();
    for kind in [ModelKind::Lewm, ModelKind::FastLewm] {
        let config = ModelConfig::preset(preset, kind, a)?;
        let device = Device::flex();
        device.seed(0);
        let model = randomise(WorldModel::new(&config, &device)?, 0.05);
        let mut engine = Engine::from_model(&model)?;
        let planner = Planner::cem(
            cem,
            0.0,
            config.frameskip,
            ActionStats {
                mean: vec![0.0; a],
                std: vec![1.0; a],
            },
        );
        let s = config.encoder.image_size;
        let mut env = fastlewm_env::make_env("two-room")?;
        env.reset(1);
        let frame = env.render(s, s).data;
        env.reset(2);
        let goal = engine.encode(&env.render(s, s).data, 1)?;
        let t = time_plan(&mut engine, &planner, &frame, &goal, repeats)?;
        let flops = plan_dynamics_flops(&config, cem.samples, cem.horizon);
        let gflops = flops.executed * cem.iterations as f64 / t.dynamics_s / 1e9;
        let name = kind.name();
        println!(
            "{name:<9} fused: dynamics {:.3} s [{:.3}, {:.3}], CEM total {:.3} s per plan; {:.2} GFLOP per \
             iteration executed ({:.2} in the burn forward), {gflops:.1} GFLOP/s",
            t.dynamics_s,
            t.dynamics_min_s,
            t.dynamics_max_s,
            t.total_s,
            flops.executed / 1e9,
            flops.reference / 1e9,
        );
        medians.push((t.dynamics_s, t.total_s));
    }
    println!(
        "LeWM / Fast-LeWM: dynamics {:.2}x, CEM total {:.2}x",
        medians[0].0 / medians[1].0,
        medians[0].1 / medians[1].1
    );
    Ok(())
}
