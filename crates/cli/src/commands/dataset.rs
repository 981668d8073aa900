use std::path::PathBuf;

use fastlewm_data::{Dataset, GOAL_OFFSET, Summary, noop_share};
use fastlewm_env::make_env;

#[derive(clap::Subcommand)]
pub enum Command {
    /// Episodes, frames, episode lengths, action statistics and columns.
    Info {
        dir: PathBuf,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Share of (start, start + 25) pairs the do-nothing policy already solves.
    Noop { dir: PathBuf },
    /// Import a stable-worldmodel HDF5 dataset (needs a build with --features hdf5).
    ImportH5(crate::commands::interop::ImportH5Args),
    /// Export a dataset as a stable-worldmodel HDF5 file (needs a build with --features hdf5).
    ExportH5(crate::commands::interop::ExportH5Args),
}

pub fn run(c: Command) -> anyhow::Result<()> {
    match c {
        Command::Info { dir, json } => {
            let s = Summary::of(&Dataset::open(&dir)?)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&s)?);
            } else {
                print!("{s}");
            }
        }
        Command::Noop { dir } => {
            let ds = Dataset::open(&dir)?;
            let env =
                make_env(&ds.meta.env).map_err(|e| anyhow::anyhow!("{}: {e}", dir.join("meta.json").display()))?;
            ds.meta
                .check_env_states()
                .map_err(|e| anyhow::anyhow!("{}: {e}", dir.join("meta.json").display()))?;
            let (solved, total) = noop_share(&ds, |s, g| env.is_success(s, g));
            anyhow::ensure!(
                total > 0,
                "{}: no episode is long enough for a {GOAL_OFFSET}-step pair",
                dir.display()
            );
            println!(
                "do-nothing solves {solved} of {total} (start, start+{GOAL_OFFSET}) pairs: {:.1}%",
                100.0 * solved as f64 / total as f64
            );
        }
        Command::ImportH5(a) => crate::commands::interop::import_h5_cmd(a)?,
        Command::ExportH5(a) => crate::commands::interop::export_h5_cmd(a)?,
    }
    Ok(())
}
