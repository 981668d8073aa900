//! `cargo run --release -p fastlewm-fuzz -- [--target NAME] [--seconds N] [--seed S]`: fuzzes
//! each reader for a bounded time and saves what made one panic under
//! `crates/fuzz/regressions/<target>/` (replayed by `cargo test -p fastlewm-fuzz`).

use clap::Parser;

#[derive(Parser)]
#[command(about = "Mutation fuzzing of fastlewm's file readers")]
struct Args {
    /// One target (npy, meta, run-config, torch, safetensors); all when absent.
    #[arg(long)]
    target: Option<String>,
    /// Seconds per target.
    #[arg(long, default_value_t = 30)]
    seconds: u64,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Feed this one input to `--target` and report (e.g. a kept finding, under a debugger).
    #[arg(long)]
    replay: Option<std::path::PathBuf>,
}

fn main() -> anyhow::Result<()> {
    let a = Args::parse();
    let targets: Vec<_> = match &a.target {
        Some(n) => vec![fastlewm_fuzz::target(n).ok_or_else(|| anyhow::anyhow!("unknown target '{n}'"))?],
        None => fastlewm_fuzz::TARGETS.iter().collect(),
    };
    let scratch = tempfile::tempdir()?;
    // After an abort or a crash (no unwinding), the input that caused it is still here.
    eprintln!("inputs are written under {}", scratch.path().display());
    if let Some(file) = &a.replay {
        let input = std::fs::read(file)?;
        for t in &targets {
            match fastlewm_fuzz::run_one(t, scratch.path(), &input) {
                Some(msg) => anyhow::bail!("{}: {} panics: {msg}", t.name, file.display()),
                None => println!("{}: {} read without a panic", t.name, file.display()),
            }
        }
        return Ok(());
    }
    let mut found = 0;
    for t in targets {
        let r = fastlewm_fuzz::fuzz(
            t,
            scratch.path(),
            a.seed,
            None,
            Some(std::time::Duration::from_secs(a.seconds)),
        );
        println!(
            "{}: {} executions in {} s, {} panics",
            t.name,
            r.executions,
            a.seconds,
            r.crashes.len()
        );
        if let Some((input, msg)) = r.crashes.first() {
            let dir = fastlewm_fuzz::regressions_dir(t);
            std::fs::create_dir_all(&dir)?;
            let hash = input.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| {
                (h ^ b as u64).wrapping_mul(0x100_0000_01b3)
            });
            let path = dir.join(format!("crash-{hash:016x}"));
            std::fs::write(&path, input)?;
            println!("  first: {msg} (kept as {})", path.display());
            found += 1;
        }
    }
    if found > 0 {
        anyhow::bail!("{found} target(s) panicked; inputs kept under crates/fuzz/regressions/");
    }
    Ok(())
}
