//! Every input the fuzzer ever made a reader panic with stays fixed, and a short fuzz run of
//! every target (fixed seed, so the same inputs each time) finds nothing.

use fastlewm_fuzz::{TARGETS, fuzz, regressions_dir, run_one};

#[test]
fn kept_findings_no_longer_panic() {
    let scratch = tempfile::tempdir().unwrap();
    let mut replayed = 0;
    for t in TARGETS {
        let Ok(entries) = std::fs::read_dir(regressions_dir(t)) else {
            continue;
        };
        for e in entries.flatten() {
            let input = std::fs::read(e.path()).unwrap();
            if let Some(msg) = run_one(t, scratch.path(), &input) {
                panic!("{}: {} panics again: {msg}", t.name, e.path().display());
            }
            replayed += 1;
        }
    }
    eprintln!("{replayed} kept findings replayed");
}

#[test]
fn a_short_fuzz_run_finds_no_panic() {
    let scratch = tempfile::tempdir().unwrap();
    for t in TARGETS {
        let r = fuzz(t, scratch.path(), 1, Some(400), None);
        assert!(
            r.crashes.is_empty(),
            "{}: {} of {} inputs panicked, first: {}",
            t.name,
            r.crashes.len(),
            r.executions,
            r.crashes[0].1
        );
    }
}
