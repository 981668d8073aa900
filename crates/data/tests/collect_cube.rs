//! Cube goes through the data crate's `collect` and `Dataset` with no special cases.

use fastlewm_data::{CollectConfig, Dataset, collect, noop_share};
use fastlewm_env::make_env;

#[test]
fn cube_collects_into_a_valid_dataset() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("cube");
    let cfg = CollectConfig {
        env: "cube".into(),
        policy: "oracle".into(),
        episodes: 4,
        image_size: 64,
        seed: 5,
        max_steps: Some(60),
        full_length: false,
        out: out.clone(),
        overwrite: false,
    };
    let meta = collect(&cfg, |_, _| {}).unwrap();
    assert_eq!(meta.episodes, 4);
    let ds = Dataset::open(&out).unwrap();
    let width: usize = ds.meta.state_columns.iter().map(|c| c.width).sum();
    assert_eq!(width, 29);
    assert_eq!(ds.meta.action_dim, 5);
    let probe = make_env("cube").unwrap();
    let (solved, total) = noop_share(&ds, |s, g| probe.is_success(s, g));
    assert!(total > 0 && solved < total, "{solved}/{total}");
}
