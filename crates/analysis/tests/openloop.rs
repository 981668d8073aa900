//! Open-loop curves with the exact analytic Two-Room model: its predictions are the env's own
//! dynamics, so the error against the encoded future frames is the encoder's read-out noise
//! only, at every horizon. A misaligned step, block or chained anchor would show at once.

use fastlewm_analysis::*;
use fastlewm_data::{CollectConfig, Dataset, collect};
use fastlewm_infer::{InferError, PlanningModel};

#[path = "../../plan/tests/support/exact_two_room.rs"]
mod exact_two_room;
use exact_two_room::ExactTwoRoom;

/// The exact model seen as a one-call-per-plan (Fast-LeWM-like) model, so the curve is built
/// by chaining two 5-block predictions.
struct Chained(ExactTwoRoom);

impl PlanningModel for Chained {
    fn names(&self) -> (&'static str, &'static str) {
        ("exact", "chained")
    }
    fn latent_dim(&self) -> usize {
        self.0.latent_dim()
    }
    fn block_dim(&self) -> usize {
        self.0.block_dim()
    }
    fn image_size(&self) -> usize {
        self.0.image_size()
    }
    fn model_calls_per_candidate(&self, _blocks: usize) -> usize {
        1
    }
    fn encode(&mut self, frames: &[u8], n: usize) -> Result<Vec<f32>, InferError> {
        self.0.encode(frames, n)
    }
    fn predict(&mut self, z: &[f32], blocks: &[f32], batch: usize, nblocks: usize) -> Result<Vec<f32>, InferError> {
        self.0.predict(z, blocks, batch, nblocks)
    }
}

#[test]
fn an_exact_model_has_near_zero_error_at_every_horizon_both_ways() {
    let tmp = tempfile::tempdir().unwrap();
    let cfg = CollectConfig {
        env: "two-room".into(),
        policy: "random".into(),
        episodes: 12,
        image_size: 64,
        seed: 4,
        max_steps: None,
        full_length: false,
        out: tmp.path().join("ds"),
        overwrite: false,
    };
    collect(&cfg, |_, _| {}).unwrap();
    let ds = Dataset::open(&tmp.path().join("ds")).unwrap();
    let stats = ds.action_stats().unwrap();
    let ol = OpenLoopConfig::default();
    let starts = start_rows(&ds, &(0..12).collect::<Vec<_>>(), &ol);
    assert!(starts.len() >= 12, "{}", starts.len());
    for s in &starts {
        assert!(ds.step_idx()[*s] as usize + 50 < ds.ep_len()[ds.ep_idx()[*s] as usize] as usize);
    }
    let mut auto = ExactTwoRoom::new(stats.clone(), 64);
    let a = open_loop(&mut auto, &ds, &stats, &starts, &ol, "autoregressive").unwrap();
    let mut chained = Chained(ExactTwoRoom::new(stats.clone(), 64));
    let c = open_loop(&mut chained, &ds, &stats, &starts, &ol, "chained").unwrap();
    for curve in [&a, &c] {
        assert_eq!(curve.t, (1..=10).map(|k| 5 * k).collect::<Vec<_>>());
        // Centroid read-out noise at 64 px is well under a world pixel (MSE < 1 px^2).
        assert!(curve.mean.iter().all(|m| *m < 1.0), "{}: {:?}", curve.label, curve.mean);
        assert!(curve.fit.unwrap().slope.abs() < 0.02);
    }
    // A model off by 3 px per call: chaining carries the offset, so the error jumps after t = 25.
    let mut drift = Chained(ExactTwoRoom {
        bias: 3.0,
        ..ExactTwoRoom::new(stats.clone(), 64)
    });
    let d = open_loop(&mut drift, &ds, &stats, &starts, &ol, "drift").unwrap();
    assert!(d.mean[5] > d.mean[4] + 5.0, "{:?}", d.mean);
    let csv = to_csv(&[a.clone(), c]);
    assert_eq!(csv.lines().count(), 1 + 20);
    write_chart(&tmp.path().join("chart"), &[a, d], "test").unwrap();
    let png = std::fs::read(tmp.path().join("chart.png")).unwrap();
    assert_eq!(&png[1..4], b"PNG");
    let svg = std::fs::read_to_string(tmp.path().join("chart.svg")).unwrap();
    assert!(svg.contains("autoregressive") && svg.contains("slope") && svg.contains("env steps"));
}
