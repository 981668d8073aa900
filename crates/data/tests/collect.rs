//! Real collection runs with the Two-Room env.

use fastlewm_data::*;

fn cfg(out: std::path::PathBuf, policy: &str, seed: u64) -> CollectConfig {
    CollectConfig {
        env: "two-room".into(),
        policy: policy.into(),
        episodes: 20,
        image_size: 32,
        seed,
        max_steps: None,
        full_length: false,
        out,
        overwrite: false,
    }
}

fn bytes_of(dir: &std::path::Path) -> Vec<(String, Vec<u8>)> {
    let mut files: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|x| x == "npy"))
        .map(|p| {
            (
                p.file_name().unwrap().to_string_lossy().into_owned(),
                std::fs::read(&p).unwrap(),
            )
        })
        .collect();
    files.sort();
    files
}

#[test]
fn same_seed_same_bytes_other_seed_other_bytes() {
    let tmp = tempfile::tempdir().unwrap();
    let a = collect(&cfg(tmp.path().join("a"), "expert", 5), |_, _| {}).unwrap();
    collect(&cfg(tmp.path().join("b"), "expert", 5), |_, _| {}).unwrap();
    collect(&cfg(tmp.path().join("c"), "expert", 6), |_, _| {}).unwrap();
    assert_eq!(a.episodes, 20);
    let (ba, bb, bc) = (
        bytes_of(&tmp.path().join("a")),
        bytes_of(&tmp.path().join("b")),
        bytes_of(&tmp.path().join("c")),
    );
    assert_eq!(ba.len(), 7);
    assert_eq!(ba, bb);
    assert_ne!(ba, bc);
}

#[test]
fn collected_episodes_follow_the_env_and_end_at_success_or_the_step_limit() {
    let tmp = tempfile::tempdir().unwrap();
    let meta = collect(&cfg(tmp.path().join("d"), "expert", 1), |_, _| {}).unwrap();
    let ds = Dataset::open(&tmp.path().join("d")).unwrap();
    assert_eq!(ds.len(), meta.frames);
    let env = fastlewm_env::make_env("two-room").unwrap();
    let mut step_env = fastlewm_env::make_env("two-room").unwrap();
    for e in 0..ds.episodes() {
        let rows = ds.episode_rows(e);
        assert!(rows.len() <= 101);
        let last = rows.end - 1;
        assert!(ds.action(last).iter().all(|v| v.is_nan()));
        // Replaying each stored action from the stored state reproduces the next state.
        for r in rows.start..last {
            step_env.set_state(&ds.state(r)).unwrap();
            step_env.step(ds.action(r)).unwrap();
            assert_eq!(step_env.state(), ds.state(r + 1), "row {r}");
            // The frame is the render of the stored state.
            let img = step_env.render(32, 32);
            assert_eq!(img.data, ds.frame(r + 1));
        }
        let _ = &env;
    }
    let random = collect(&cfg(tmp.path().join("r"), "random", 1), |_, _| {}).unwrap();
    assert_eq!(random.policy, "random");
}

#[test]
fn unknown_env_or_policy_writes_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let mut c = cfg(tmp.path().join("x"), "expert", 0);
    c.env = "mars".into();
    let e = collect(&c, |_, _| {}).unwrap_err().to_string();
    assert!(e.contains("unknown environment 'mars'"), "{e}");
    let e = collect(&cfg(tmp.path().join("x"), "teleport", 0), |_, _| {})
        .unwrap_err()
        .to_string();
    assert!(e.contains("unknown policy 'teleport'"), "{e}");
    assert_eq!(std::fs::read_dir(tmp.path()).unwrap().count(), 0);
}
