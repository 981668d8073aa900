//! How far a run's evaluation mode is from its training mode: the losses of its weights on
//! training and validation clips in training mode (batch statistics), in evaluation mode with
//! the BatchNorm statistics it saved, and in evaluation mode after precise BatchNorm
//! (`fastlewm_train::calibrate`). docs/results.md "Issue 25 in progress" quotes its output.
//!
//! `cargo run --release -p fastlewm-train --example eval_mode_gap -- RUN DATA [OUT]` (OUT: a
//! directory to write the calibrated weights into, beside a copy of RUN/config.json).

use std::path::Path;

use burn::prelude::*;
use fastlewm_data::{ClipSampler, Dataset};
use fastlewm_model::WorldModel;
use fastlewm_train::*;

/// Batches of each measurement.
const BATCHES: usize = 4;

type Result<T> = std::result::Result<T, Box<dyn std::error::Error>>;

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    if args.len() < 3 {
        return Err("usage: eval_mode_gap RUN DATA [OUT]".into());
    }
    let run = RunDir::new(Path::new(&args[1]));
    let ds = Dataset::open(Path::new(&args[2]))?;
    let cfg = run.read_config()?;
    let dev = cpu_device();
    let saved = WorldModel::load(&cfg.model, &run.weights(), &dev)?;
    let (train, val) = split_clips(
        &ds,
        &cfg.model,
        cfg.train.val_fraction,
        cfg.train.seed,
        ClipLengths::Full,
    )?;
    let t = TrainConfig {
        val_batches: BATCHES,
        ..cfg.train.clone()
    };
    let eval_mode = |m: &WorldModel, what: &str| -> Result<()> {
        for (clips, name) in [(&train, "training"), (&val, "validation")] {
            if let Some(v) = validate(m, &ds, &cfg.action_stats, clips, &t, &dev, 0)? {
                println!(
                    "{what}, {name} clips: loss {:.4}, prediction {:.4}, SIGReg {:.3}",
                    v.loss, v.prediction, v.sigreg
                );
            }
        }
        Ok(())
    };
    let ad = dev.clone().autodiff();
    let trainable = saved.on_device(&ad)?;
    let mut sampler = ClipSampler::new(train.clone(), t.batch_size, cfg.train.seed ^ 0x7a1);
    for i in 0..BATCHES {
        let (frames, actions) = batch_tensors(sampler.batch(&ds, &cfg.action_stats, i as u64), &ad);
        let l = trainable.loss(frames, actions)?;
        println!(
            "training mode, training batch {i}: loss {:.4}, prediction {:.4}, SIGReg {:.3}",
            l.total.into_scalar::<f32>(),
            l.prediction.into_scalar::<f32>(),
            l.sigreg.into_scalar::<f32>()
        );
    }
    eval_mode(&saved, "evaluation mode as saved")?;
    let calibrated = calibrate(trainable, &ds, &cfg.action_stats, &train, &t, &dev)?.valid();
    eval_mode(&calibrated, "evaluation mode after precise BatchNorm")?;
    if let Some(out) = args.get(3) {
        calibrated.save(&Path::new(out).join("model.safetensors"))?;
        println!("wrote {out}/model.safetensors");
    }
    Ok(())
}
