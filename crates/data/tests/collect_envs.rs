//! PushT and Reacher go through the data crate's `collect` and `Dataset` with no special cases.

use fastlewm_data::{CollectConfig, Dataset, collect, noop_share};
use fastlewm_env::make_env;

#[test]
fn pusht_and_reacher_collect_into_valid_datasets() {
    for (env, policy, cols) in [("pusht", "expert", 7usize), ("reacher", "random", 4)] {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join(env);
        let cfg = CollectConfig {
            env: env.into(),
            policy: policy.into(),
            episodes: 6,
            image_size: 64,
            seed: 3,
            max_steps: Some(60),
            full_length: false,
            out: out.clone(),
            overwrite: false,
        };
        let meta = collect(&cfg, |_, _| {}).unwrap();
        assert_eq!(meta.episodes, 6);
        let ds = Dataset::open(&out).unwrap();
        let width: usize = ds.meta.state_columns.iter().map(|c| c.width).sum();
        assert_eq!(width, cols);
        let probe = make_env(env).unwrap();
        let (solved, total) = noop_share(&ds, |s, g| probe.is_success(s, g));
        assert!(total > 0 && solved < total, "{env}: {solved}/{total}");
    }
}
