//! The planner, costs and protocol driven by an exact analytic Two-Room model: its latent
//! is the agent position read off the frame, its dynamics the env's own step rule. With a
//! perfect model the planner must solve the protocol's pairs far above the do-nothing rate.

use fastlewm_data::{ActionStats, CollectConfig, Dataset, collect};
use fastlewm_plan::cost::DynamicsTimer;
use fastlewm_plan::cost::plan_costs;
use fastlewm_plan::*;

#[path = "support/exact_two_room.rs"]
mod exact_two_room;
use exact_two_room::ExactTwoRoom;

fn dataset(dir: &std::path::Path) -> Dataset {
    let cfg = CollectConfig {
        env: "two-room".into(),
        policy: "expert".into(),
        episodes: 60,
        image_size: 64,
        seed: 3,
        max_steps: None,
        full_length: false,
        out: dir.join("ds"),
        overwrite: false,
    };
    collect(&cfg, |_, _| {}).unwrap();
    Dataset::open(&dir.join("ds")).unwrap()
}

#[test]
fn a_perfect_model_solves_the_protocol_far_above_do_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = dataset(tmp.path());
    let stats = ds.action_stats().unwrap();
    let mut model = ExactTwoRoom::new(stats.clone(), 64);
    let cem = CemConfig {
        samples: 100,
        iterations: 10,
        elites: 10,
        ..Default::default()
    };
    let planner = Planner::cem(cem, 0.0, 5, stats);
    let cfg = EvalConfig {
        episodes: 20,
        ..Default::default()
    };
    let mut calls = 0;
    let report = evaluate(&mut model, &planner, &ds, &cfg, &mut |_, _, _| calls += 1, None).unwrap();
    assert_eq!(calls, 20);
    assert_eq!(report.episodes, 20);
    eprintln!(
        "exact model: {} / 20, noop {}",
        report.successes, report.noop_success_rate
    );
    assert!(report.success_rate >= 0.8, "success {}", report.success_rate);
    assert!(report.success_rate > report.noop_success_rate + 0.3);
    assert!(report.timing.plans >= 20 && report.timing.cem_s >= report.timing.dynamics_s);
    for r in &report.per_episode {
        assert_eq!(r.goal_row, r.start_row + 25);
        assert!(r.steps_used <= 50);
        if !r.success {
            assert_eq!(r.steps_used, 50);
        }
    }
    let json = serde_json::to_value(&report).unwrap();
    for key in [
        "env",
        "model",
        "variant",
        "episodes",
        "successes",
        "success_rate",
        "noop_success_rate",
        "random_success_rate",
        "success_interval",
        "noop_interval",
        "random_interval",
        "timing",
        "per_episode",
    ] {
        assert!(json.get(key).is_some(), "{key}");
    }
    // Every rate is printed with its 95% Wilson interval.
    let k = report.successes;
    assert_eq!(report.success_interval, wilson95(k, 20));
    let table = markdown_table(std::slice::from_ref(&report));
    let cell = format!("| {k}/20: {:.1}% {} |", 100.0 * report.success_rate, wilson95(k, 20));
    assert!(
        table.contains("| two-room | exact | full |") && table.contains(&cell),
        "{cell} not in\n{table}"
    );
    let noop = report.per_episode.iter().filter(|r| r.noop_success).count();
    assert!(table.contains(&format!(" {} |", wilson95(noop, 20))), "{table}");

    // A report written before the intervals still loads, and recounting fills them in.
    let mut old = json.clone();
    for key in ["success_interval", "noop_interval", "random_interval"] {
        old.as_object_mut().unwrap().remove(key);
    }
    let mut old: EvalReport = serde_json::from_value(old).unwrap();
    assert_eq!(old.success_interval, Interval { lower: 0.0, upper: 1.0 });
    old.recount();
    assert_eq!(serde_json::to_value(&old).unwrap(), json);

    // The paired test: a report against itself has no discordant episode.
    let same = mcnemar(&report, &report, ["a.json", "b.json"]).unwrap();
    assert_eq!((same.b, same.c, same.p), (0, 0, 1.0));
    // Flipping outcomes counts them as discordant, each way.
    let mut other = report.clone();
    let flips: Vec<usize> = (0..other.per_episode.len()).filter(|i| i % 4 == 0).collect();
    for &i in &flips {
        other.per_episode[i].success = !other.per_episode[i].success;
    }
    let t = mcnemar(&report, &other, ["a.json", "b.json"]).unwrap();
    let won = flips.iter().filter(|&&i| report.per_episode[i].success).count();
    assert_eq!((t.b, t.c), (won, flips.len() - won));
    assert_eq!(t, McNemar::exact(won, flips.len() - won));
    // Other episodes, or none recorded, are refused in one line naming the file.
    let mut reseeded = report.clone();
    reseeded.seed = 7;
    let e = mcnemar(&report, &reseeded, ["a.json", "b.json"]).unwrap_err();
    assert!(
        e.contains("a.json and b.json are not the same episodes") && !e.contains('\n'),
        "{e}"
    );
    let mut moved = report.clone();
    moved.per_episode[3].start_row += 1;
    let e = mcnemar(&report, &moved, ["a.json", "b.json"]).unwrap_err();
    assert!(e.contains("episode 3 runs rows"), "{e}");
    let mut bare = report.clone();
    bare.per_episode.clear();
    let e = mcnemar(&report, &bare, ["a.json", "b.json"]).unwrap_err();
    assert!(e.starts_with("b.json: no per-episode outcomes"), "{e}");
}

#[test]
fn self_consistency_is_zero_for_a_consistent_model_and_positive_otherwise() {
    let stats = ActionStats {
        mean: vec![0.0, 0.0],
        std: vec![1.0, 1.0],
    };
    let cands: Vec<f32> = (0..3 * 50).map(|i| ((i * 7919) % 13) as f32 / 6.0 - 1.0).collect();
    let z0 = [60.0, 150.0];
    let goal = [80.0, 140.0];
    let mut t = DynamicsTimer::default();
    let mut exact = ExactTwoRoom {
        stats: stats.clone(),
        size: 64,
        bias: 0.0,
    };
    let plain = plan_costs(&mut exact, &z0, &goal, &cands, 3, 5, 0.0, &[2, 3], &mut t).unwrap();
    let sc = plan_costs(&mut exact, &z0, &goal, &cands, 3, 5, 1.0, &[2, 3], &mut t).unwrap();
    assert_eq!(plain, sc);
    let mut drifting = ExactTwoRoom {
        stats,
        size: 64,
        bias: 0.5,
    };
    let plain = plan_costs(&mut drifting, &z0, &goal, &cands, 3, 5, 0.0, &[2, 3], &mut t).unwrap();
    let sc = plan_costs(&mut drifting, &z0, &goal, &cands, 3, 5, 1.0, &[2, 3], &mut t).unwrap();
    for (p, s) in plain.iter().zip(&sc) {
        // ztilde_H carries the bias twice, zhat_H once: the term is ||(0.5, 0.5)||^2 = 0.5.
        assert!((s - p - 0.5).abs() < 1e-3, "{s} vs {p}");
    }
    assert_eq!(t.calls, 6);
    // Three hops: ztilde_H carries the bias three times, zhat_H once: ||(1, 1)||^2 = 2.
    let hops = plan_costs(&mut drifting, &z0, &goal, &cands, 3, 5, 1.0, &[1, 1, 3], &mut t).unwrap();
    for (p, s) in plain.iter().zip(&hops) {
        assert!((s - p - 2.0).abs() < 1e-3, "{s} vs {p}");
    }
    assert_eq!(t.calls, 9);
    // Hops that do not add up to the horizon are an error, not a silent truncation.
    let e = plan_costs(&mut drifting, &z0, &goal, &cands, 3, 5, 1.0, &[2, 2], &mut t).unwrap_err();
    assert!(e.to_string().contains("adding up to the horizon's 5 blocks"), "{e}");
}

#[test]
fn shards_merge_into_the_unsharded_evaluation() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = dataset(tmp.path());
    let stats = ds.action_stats().unwrap();
    let cem = CemConfig {
        samples: 30,
        iterations: 3,
        elites: 5,
        ..Default::default()
    };
    let planner = Planner::cem(cem, 0.0, 5, stats.clone());
    let run = |shard: Option<Shard>| {
        let mut model = exact_two_room::ExactTwoRoom::new(stats.clone(), 64);
        let cfg = EvalConfig {
            episodes: 7,
            shard,
            ..Default::default()
        };
        evaluate(&mut model, &planner, &ds, &cfg, &mut |_, _, _| {}, None).unwrap()
    };
    let whole = run(None);
    let shards: Vec<EvalReport> = (1..=3).map(|k| run(Some(Shard { index: k, count: 3 }))).collect();
    assert_eq!(shards.iter().map(|r| r.episodes).collect::<Vec<_>>(), vec![3, 2, 2]);
    assert!(shards[1].per_episode.iter().all(|e| e.episode % 3 == 1));
    let names: Vec<String> = (1..=3).map(|k| format!("shard{k}.json")).collect();
    // Any order of the files merges to the same report.
    let reversed: Vec<EvalReport> = shards.iter().rev().cloned().collect();
    let rev_names: Vec<String> = names.iter().rev().cloned().collect();
    for (reports, names) in [(&shards, &names), (&reversed, &rev_names)] {
        let merged = merge(reports, names).unwrap();
        assert_eq!(
            serde_json::to_value(&merged.per_episode).unwrap(),
            serde_json::to_value(&whole.per_episode).unwrap()
        );
        assert_eq!(
            (merged.episodes, merged.successes, merged.shard),
            (7, whole.successes, None)
        );
        assert_eq!(merged.success_rate, whole.success_rate);
        assert_eq!(merged.noop_success_rate, whole.noop_success_rate);
        // The intervals are the whole protocol's, not the first shard's.
        assert_eq!(
            (merged.success_interval, merged.noop_interval, merged.random_interval),
            (whole.success_interval, whole.noop_interval, whole.random_interval)
        );
        assert_eq!(merged.timing.plans, whole.timing.plans);
    }
    let err = merge(&shards[..2], &names[..2]).unwrap_err();
    assert_eq!(err, "shard 3/3 is missing");
    let dup = vec![shards[0].clone(), shards[0].clone(), shards[2].clone()];
    assert!(
        merge(&dup, &names)
            .unwrap_err()
            .contains("shard2.json: shard 1/3 is also shard1.json")
    );
    let mut other = shards[2].clone();
    other.seed = 43;
    let mixed = vec![shards[0].clone(), shards[1].clone(), other];
    assert!(merge(&mixed, &names).unwrap_err().contains("another evaluation"));
    assert!(
        merge(std::slice::from_ref(&whole), &names[..1])
            .unwrap_err()
            .contains("not a shard's report")
    );
    let empty = EvalConfig {
        episodes: 2,
        shard: Some(Shard { index: 3, count: 3 }),
        ..Default::default()
    };
    let mut model = exact_two_room::ExactTwoRoom::new(stats, 64);
    let e = evaluate(&mut model, &planner, &ds, &empty, &mut |_, _, _| {}, None).unwrap_err();
    assert!(e.to_string().contains("holds none"), "{e}");
    assert_eq!("2/4".parse::<Shard>().unwrap(), Shard { index: 2, count: 4 });
    for bad in ["0/4", "5/4", "2", "a/b", "1/0"] {
        assert!(bad.parse::<Shard>().is_err(), "{bad}");
    }
}

#[test]
fn held_out_starts_come_only_from_the_chosen_episodes() {
    let tmp = tempfile::tempdir().unwrap();
    let ds = dataset(tmp.path());
    let stats = ds.action_stats().unwrap();
    let cem = CemConfig {
        samples: 20,
        iterations: 2,
        elites: 4,
        ..Default::default()
    };
    let planner = Planner::cem(cem, 0.0, 5, stats.clone());
    let (train, held_out) = fastlewm_data::split_episodes(ds.episodes(), 0.2, 0);
    let mut model = ExactTwoRoom::new(stats, 64);
    let cfg = EvalConfig {
        episodes: 6,
        starts: fastlewm_data::Starts::HeldOut,
        start_episodes: Some(held_out.clone()),
        ..Default::default()
    };
    // Episode 1 is filmed: its start frame and one frame after every env step, nothing else.
    let mut filmed: Vec<(usize, usize)> = Vec::new();
    let mut frame = |ep: usize, step: usize, f: &[u8], goal: &[u8]| {
        assert_eq!((f.len(), goal.len()), (64 * 64 * 3, 64 * 64 * 3));
        filmed.push((ep, step));
    };
    let film = Filming {
        wants: &|ep| ep == 1,
        frame: &mut frame,
    };
    let report = evaluate(&mut model, &planner, &ds, &cfg, &mut |_, _, _| {}, Some(film)).unwrap();
    let used = report.per_episode[1].steps_used;
    assert_eq!(filmed, (0..=used).map(|s| (1, s)).collect::<Vec<_>>());
    assert_eq!(
        (report.starts, report.start_episodes),
        (fastlewm_data::Starts::HeldOut, held_out.len())
    );
    for r in &report.per_episode {
        let ep = ds.ep_idx()[r.start_row] as usize;
        assert!(
            held_out.contains(&ep) && !train.contains(&ep),
            "start row {} of episode {ep}",
            r.start_row
        );
    }
    let json = serde_json::to_value(&report).unwrap();
    assert_eq!(json["starts"], "held-out");
    // A report from before `starts` reads back as LeWM's whole-dataset protocol.
    let mut old = json.clone();
    old.as_object_mut().unwrap().remove("starts");
    let back: EvalReport = serde_json::from_value(old).unwrap();
    assert_eq!(back.starts, fastlewm_data::Starts::All);
}
