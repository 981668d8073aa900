//! The LeWM ecosystem's files: `import-lewm` / `export-lewm` (checkpoints <-> runs) and
//! `dataset import-h5` / `dataset export-h5` (stable-worldmodel HDF5 <-> our datasets; needs a
//! build with `--features hdf5`).

use std::path::PathBuf;
#[cfg(feature = "hdf5")]
use std::time::Instant;

use fastlewm_data::Dataset;
use fastlewm_interop::{RunContext, export_lewm, import_lewm};

#[derive(clap::Args)]
pub struct ImportLewmArgs {
    /// The checkpoint: a LeWM state dict (`weights.pt`, `model.safetensors`) or a Fast-LeWM
    /// release file (`Fast-lewm_<env>_object.ckpt`, `*_weights.ckpt`, a plain state dict).
    #[arg(long)]
    weights: PathBuf,
    /// The model config as JSON. LeWM: required (`config.json` released beside the weights,
    /// or the resolved training config). Fast-LeWM release: optional, read from the shapes;
    /// give one only for head counts or a frameskip other than the release's (see
    /// docs/lewm-interop.md).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Dataset the model will plan on: gives the env, the frame size to check against and the
    /// action statistics (LeWM checkpoints carry none; LeWM z-scores with the training set's).
    #[arg(long)]
    data: PathBuf,
    /// Primitive actions per action block, unless the config names one (LeWM: 5).
    #[arg(long, default_value_t = 5)]
    frameskip: usize,
    /// Output run directory.
    #[arg(long)]
    out: PathBuf,
    #[arg(long)]
    force: bool,
}

pub fn import_lewm_cmd(a: ImportLewmArgs) -> anyhow::Result<()> {
    let ds = Dataset::open(&a.data)?;
    let ctx = RunContext {
        env: ds.meta.env.clone(),
        image_size: ds.image_size(),
        action_stats: ds.action_stats()?,
        dataset: a.data.display().to_string(),
    };
    let rc = import_lewm(&a.weights, a.config.as_deref(), a.frameskip, &ctx, &a.out, a.force)?;
    let (m, e) = (&rc.model, &rc.model.encoder);
    let dynamics = match m.kind {
        fastlewm_model::ModelKind::Lewm => format!("LeWM, predictor depth {}, history {}", m.lewm.depth, m.history),
        fastlewm_model::ModelKind::FastLewm => format!(
            "Fast-LeWM ({}), prefix encoder depth {}, predictor depth {}",
            m.variant.name(),
            m.fast.prefix_depth,
            m.fast.predictor_depth
        ),
    };
    println!(
        "imported {} into {}: {dynamics}, ViT {}px/{} width {} depth {}, A = {}, env {}",
        a.weights.display(),
        a.out.display(),
        e.image_size,
        e.patch_size,
        e.width,
        e.depth,
        m.action_dim,
        rc.env
    );
    Ok(())
}

#[derive(clap::Args)]
pub struct ExportLewmArgs {
    /// A LeWM or Fast-LeWM run directory (trained here or imported).
    run: PathBuf,
    /// Output directory: weights.pt, model.safetensors (LeWM's or the release's keys),
    /// config.json, action_stats.json.
    #[arg(long)]
    out: PathBuf,
    #[arg(long)]
    force: bool,
}

pub fn export_lewm_cmd(a: ExportLewmArgs) -> anyhow::Result<()> {
    export_lewm(&a.run, &a.out, a.force)?;
    println!(
        "exported {} to {}/{{{}}}",
        a.run.display(),
        a.out.display(),
        fastlewm_interop::lewm_checkpoint::EXPORT_FILES.join(",")
    );
    Ok(())
}

#[derive(clap::Args)]
#[cfg_attr(not(feature = "hdf5"), allow(dead_code))]
pub struct ImportH5Args {
    /// A stable-worldmodel HDF5 dataset.
    file: PathBuf,
    /// Output dataset directory (written under a temporary name, renamed when complete).
    #[arg(long)]
    out: PathBuf,
    /// Resize frames to this side (pixel-area averaging when shrinking).
    #[arg(long)]
    image_size: Option<usize>,
    /// Env the data comes from (default: the file's `env` attribute, else guessed from its
    /// name: two-room, pusht, reacher, cube).
    #[arg(long)]
    env: Option<String>,
    #[arg(long)]
    force: bool,
}

#[derive(clap::Args)]
#[cfg_attr(not(feature = "hdf5"), allow(dead_code))]
pub struct ExportH5Args {
    /// Our dataset directory.
    dir: PathBuf,
    /// Output HDF5 file.
    #[arg(long)]
    out: PathBuf,
    #[arg(long)]
    force: bool,
}

#[cfg(feature = "hdf5")]
pub fn import_h5_cmd(a: ImportH5Args) -> anyhow::Result<()> {
    use fastlewm_interop::h5::{H5Source, ImportOptions};
    let src = H5Source::open(&a.file)?;
    let env = a
        .env
        .clone()
        .or_else(|| src.layout.env.clone())
        .or_else(|| fastlewm_env::env_from_file_name(&a.file).map(str::to_string))
        .ok_or_else(|| {
            anyhow::anyhow!(
                "{}: cannot tell the env from the file; pass --env (two-room, pusht, reacher, cube)",
                a.file.display()
            )
        })?;
    if !fastlewm_env::ENV_NAMES.contains(&env.as_str()) {
        anyhow::bail!(
            "{}: unknown environment '{env}' (known: {})",
            a.file.display(),
            fastlewm_env::ENV_NAMES.join(", ")
        );
    }
    let opts = ImportOptions {
        env,
        image_size: a.image_size,
        force: a.force,
    };
    let pb = crate::progress::bar(src.layout.rows as u64, "rows");
    let start = Instant::now();
    let meta = src.import(&a.out, &opts, &mut |r| pb.set_position(r as u64))?;
    pb.finish_and_clear();
    let secs = start.elapsed().as_secs_f64();
    let mb = std::fs::metadata(&a.file).map(|m| m.len()).unwrap_or(0) as f64 / 1e6;
    println!(
        "imported {} rows, {} episodes ({}px, A = {}, state: {}) into {} in {secs:.1} s: {:.0} rows/s, {:.1} MB/s of HDF5",
        meta.frames,
        meta.episodes,
        meta.image_size,
        meta.action_dim,
        meta.state_columns
            .iter()
            .map(|c| format!("{}[{}]", c.name, c.width))
            .collect::<Vec<_>>()
            .join(" "),
        a.out.display(),
        meta.frames as f64 / secs,
        mb / secs
    );
    if !src.layout.skipped.is_empty() {
        println!("not imported: {}", src.layout.skipped.join(", "));
    }
    Ok(())
}

#[cfg(feature = "hdf5")]
pub fn export_h5_cmd(a: ExportH5Args) -> anyhow::Result<()> {
    let ds = Dataset::open(&a.dir)?;
    let pb = crate::progress::bar(ds.len() as u64, "rows");
    let start = Instant::now();
    fastlewm_interop::h5::export_h5(&ds, &a.out, a.force, &mut |r| pb.set_position(r as u64))?;
    pb.finish_and_clear();
    let secs = start.elapsed().as_secs_f64();
    let mb = std::fs::metadata(&a.out).map(|m| m.len()).unwrap_or(0) as f64 / 1e6;
    println!(
        "exported {} rows to {} ({mb:.1} MB) in {secs:.1} s: {:.0} rows/s",
        ds.len(),
        a.out.display(),
        ds.len() as f64 / secs
    );
    Ok(())
}

#[cfg(not(feature = "hdf5"))]
fn no_hdf5(file: &std::path::Path) -> anyhow::Result<()> {
    anyhow::bail!(
        "{}: this fastlewm was built without HDF5 support; rebuild with `cargo build --release -p fastlewm --features hdf5` (needs the system package libhdf5-dev)",
        file.display()
    )
}

#[cfg(not(feature = "hdf5"))]
pub fn import_h5_cmd(a: ImportH5Args) -> anyhow::Result<()> {
    no_hdf5(&a.file)
}

#[cfg(not(feature = "hdf5"))]
pub fn export_h5_cmd(a: ExportH5Args) -> anyhow::Result<()> {
    no_hdf5(&a.out)
}
