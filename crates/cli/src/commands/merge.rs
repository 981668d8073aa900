//! `fastlewm merge`: the JSON reports of `eval --shard K/N` joined into the report of the
//! unsharded evaluation (crates/plan/src/shard.rs says what must agree).

use std::path::PathBuf;

use fastlewm_plan::{EvalReport, markdown_table, merge};

use super::eval::write_json;

#[derive(clap::Args, Clone)]
pub struct Args {
    /// The shards' reports (`eval --shard K/N --out FILE`), every shard of one evaluation once,
    /// in any order. Reports of `--seeds` (lists) merge seed by seed.
    #[arg(required = true)]
    pub shards: Vec<PathBuf>,
    /// Where to write the merged report.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// A shard file: one report, or one per seed (`eval --seeds`).
fn read(path: &PathBuf) -> anyhow::Result<(Vec<EvalReport>, bool)> {
    let text = std::fs::read_to_string(path).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let value: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| anyhow::anyhow!("{}: not JSON: {e}", path.display()))?;
    let list = value.is_array();
    let reports = if list {
        serde_json::from_value(value)
    } else {
        serde_json::from_value(value).map(|r| vec![r])
    }
    .map_err(|e| anyhow::anyhow!("{}: not an eval report: {e}", path.display()))?;
    Ok((reports, list))
}

pub fn run(a: Args) -> anyhow::Result<()> {
    let mut files = Vec::new();
    for p in &a.shards {
        files.push(read(p)?);
    }
    if let Some(out) = &a.out {
        let inputs: Vec<&std::path::Path> = a.shards.iter().map(PathBuf::as_path).collect();
        fastlewm_data::replace::check_outside(out, &inputs)?;
    }
    let (len, list) = (files[0].0.len(), files[0].1);
    if let Some((i, _)) = files.iter().enumerate().find(|(_, f)| f.0.len() != len || f.1 != list) {
        anyhow::bail!(
            "{}: holds {} report(s), but {} holds {len}: shards of one evaluation hold the same seeds",
            a.shards[i].display(),
            files[i].0.len(),
            a.shards[0].display()
        );
    }
    let names: Vec<String> = a.shards.iter().map(|p| p.display().to_string()).collect();
    let mut merged = Vec::with_capacity(len);
    for s in 0..len {
        let reports: Vec<EvalReport> = files.iter().map(|f| f.0[s].clone()).collect();
        merged.push(merge(&reports, &names).map_err(anyhow::Error::msg)?);
    }
    print!("{}", markdown_table(&merged));
    if let Some(out) = &a.out {
        if list {
            write_json(out, &merged)?;
        } else {
            write_json(out, &merged[0])?;
        }
        println!("wrote {}", out.display());
    }
    Ok(())
}
