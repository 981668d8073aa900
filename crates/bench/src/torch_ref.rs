//! The PyTorch side of `bench plan --compare-torch` and `bench train --compare-torch`: a venv
//! with torch under the project's ignored `.cache/`, and a long-lived script process
//! (`crates/bench/pytorch/cem_bench.py --serve`, `crates/bench/pytorch/train_bench.py`) that works on request. One
//! process for the whole benchmark, so torch runs interleave with ours and torch.compile
//! compiles once.

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, ChildStdout, Command, Stdio};

use anyhow::{Context, bail};
use fastlewm_model::ModelConfig;
use serde::Deserialize;

/// The torch engines the script runs, in the order the benchmark interleaves them.
pub const TORCH_ENGINES: [&str; 2] = ["torch-eager", "torch-compile"];

/// The source checkout the scripts and the venv live in: `FASTLEWM_ROOT` when set (a binary
/// carried to another machine, scripts/gpu-check.sh), else the checkout this binary was built
/// from.
pub fn project_root() -> PathBuf {
    match std::env::var_os("FASTLEWM_ROOT") {
        Some(root) => PathBuf::from(root),
        None => Path::new(env!("CARGO_MANIFEST_DIR")).join("../.."),
    }
}

pub fn script_path() -> PathBuf {
    project_root().join("crates/bench/pytorch/cem_bench.py")
}

pub fn train_script_path() -> PathBuf {
    project_root().join("crates/bench/pytorch/train_bench.py")
}

pub fn venv_dir() -> PathBuf {
    project_root().join(".cache/torch-venv")
}

fn venv_python() -> PathBuf {
    venv_dir().join("bin/python")
}

/// Whether `python` has a real torch. Run from `/` and asking for a version: from a folder that
/// holds a `torch/` directory, `import torch` alone would succeed on a namespace package.
fn imports_torch(python: &Path) -> bool {
    Command::new(python)
        .args(["-c", "import torch, numpy; torch.__version__"])
        .current_dir("/")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|s| s.success())
}

/// Runs a setup step, turning a failure into its last line of output.
fn setup_step(cmd: &mut Command, what: &str) -> Result<(), String> {
    let out = cmd.output().map_err(|e| format!("{what}: {e}"))?;
    if out.status.success() {
        return Ok(());
    }
    let text = String::from_utf8_lossy(&out.stderr).to_string() + &String::from_utf8_lossy(&out.stdout);
    let last = text.lines().rev().find(|l| !l.trim().is_empty()).unwrap_or("no output");
    Err(format!("{what} failed ({}): {}", out.status, last.trim()))
}

/// The Python that runs the reference: `FASTLEWM_PYTHON` when set (used as it is, e.g. a
/// machine's own `python3` with PyTorch and CUDA; it must import torch and numpy), else the
/// project's venv, created with the reference requirements (torch among them) on first use
/// (one time; PyPI's default torch wheel brings its CUDA libraries along: several GB).
pub fn ensure_venv() -> anyhow::Result<PathBuf> {
    if let Some(given) = std::env::var_os("FASTLEWM_PYTHON").filter(|p| !p.is_empty()) {
        let given = PathBuf::from(given);
        anyhow::ensure!(
            imports_torch(&given),
            "FASTLEWM_PYTHON={}: it cannot import torch and numpy",
            given.display()
        );
        return Ok(given);
    }
    let python = venv_python();
    if imports_torch(&python) {
        return Ok(python);
    }
    let dir = venv_dir();
    let fail = |reason: String| anyhow::anyhow!("could not set up the torch venv at {}: {reason}", dir.display());
    if !python.exists() {
        setup_step(
            Command::new("python3").arg("-m").arg("venv").arg(&dir),
            "python3 -m venv",
        )
        .map_err(fail)?;
    }
    // The same requirements as the reference tests' venv (scripts/python-env).
    let requirements = project_root().join("scripts/python-requirements.txt");
    eprintln!(
        "installing {} into {} (one time; several GB) ...",
        requirements.display(),
        dir.display()
    );
    setup_step(
        Command::new(&python)
            .args(["-m", "pip", "install", "--quiet", "-r"])
            .arg(&requirements),
        "pip install -r scripts/python-requirements.txt",
    )
    .map_err(fail)?;
    if !imports_torch(&python) {
        return Err(fail("torch installed but `import torch` fails".into()));
    }
    Ok(python)
}

/// What the script reports about one of its models.
#[derive(Clone, Debug, Deserialize)]
pub struct TorchModel {
    pub model: String,
    pub parameters: BTreeMap<String, usize>,
    pub total: usize,
    /// Matmul/attention FLOPs of one `predict` of all candidates, counted by torch.
    pub flop_per_iteration: f64,
}

#[derive(Deserialize)]
struct Ready {
    torch: String,
    threads: usize,
    #[serde(default)]
    device: String,
    models: Vec<TorchModel>,
}

/// One timed torch plan.
#[derive(Clone, Debug, Deserialize)]
pub struct TorchPlan {
    pub plan_s: f64,
    pub dynamics_s: f64,
    /// How torch.compile compiled (freezing or not), for the report.
    pub note: Option<String>,
}

#[derive(Deserialize)]
#[serde(untagged)]
enum Reply {
    Plan(TorchPlan),
    Error { error: String },
}

/// A running bench script: it prints one JSON line when ready, then answers each JSON request
/// line with one JSON line. Closing its stdin (on drop) ends it.
pub struct ScriptWorker {
    child: Child,
    stdin: Option<ChildStdin>,
    stdout: BufReader<ChildStdout>,
    script: PathBuf,
}

impl ScriptWorker {
    /// Starts `python script args..` and returns it with its ready line. PyTorch's allocator
    /// puts buffers of 2 MiB and more on transparent huge pages when `THP_MEM_ALLOC_ENABLE` is
    /// set: our engine keeps its weights and large buffers on them, so torch gets them too
    /// (torch eager per iteration, medians of 12 interleaved runs each: LeWM 491 -> 474 ms,
    /// Fast-LeWM 58.5 -> 57.8 ms).
    pub fn start(python: &Path, script: &Path, args: &[std::ffi::OsString]) -> anyhow::Result<(Self, String)> {
        let mut child = Command::new(python)
            .env("THP_MEM_ALLOC_ENABLE", "1")
            .arg(script)
            .args(args)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit())
            .spawn()
            .with_context(|| format!("could not start {} {}", python.display(), script.display()))?;
        let stdin = child.stdin.take();
        let stdout = BufReader::new(child.stdout.take().expect("piped stdout"));
        let mut worker = Self {
            child,
            stdin,
            stdout,
            script: script.to_path_buf(),
        };
        let mut line = String::new();
        if worker.stdout.read_line(&mut line)? == 0 {
            let status = worker.child.wait()?;
            bail!(
                "{} exited ({status}) before it was ready; see its messages above",
                script.display()
            );
        }
        Ok((worker, line))
    }

    /// Sends one request and returns the reply line; `what` names the request in errors.
    pub fn ask(&mut self, req: &serde_json::Value, what: &str) -> anyhow::Result<String> {
        let stdin = self.stdin.as_mut().context("the torch script's stdin is closed")?;
        writeln!(stdin, "{req}").context("the torch script stopped")?;
        stdin.flush()?;
        let mut line = String::new();
        if self.stdout.read_line(&mut line)? == 0 {
            bail!("{} stopped while {what}", self.script.display());
        }
        Ok(line)
    }
}

impl Drop for ScriptWorker {
    fn drop(&mut self) {
        // Closing stdin ends the script's request loop.
        drop(self.stdin.take());
        let _ = self.child.wait();
    }
}

/// The running plan script.
pub struct TorchWorker {
    worker: ScriptWorker,
    pub torch_version: String,
    pub threads: usize,
    /// `cpu` or the GPU's name.
    pub device: String,
    pub models: Vec<TorchModel>,
}

/// The CEM budget both sides run.
#[derive(Clone, Copy, Debug)]
pub struct Budget {
    pub samples: usize,
    pub iterations: usize,
    pub elites: usize,
}

/// Writes `value` as JSON to a per-process temporary file named after `stem`.
pub fn temp_json(stem: &str, value: &impl serde::Serialize) -> anyhow::Result<PathBuf> {
    let path = std::env::temp_dir().join(format!("fastlewm-{stem}-{}.json", std::process::id()));
    std::fs::write(&path, serde_json::to_string(value)?).with_context(|| format!("{}", path.display()))?;
    Ok(path)
}

impl TorchWorker {
    /// Starts the script on `configs` (written as JSON to temporary files) on torch device
    /// `device` (`cpu`, `cuda`) and waits until it has built the models and reported their
    /// parameter counts and FLOPs.
    pub fn start(python: &Path, configs: &[ModelConfig], budget: Budget, device: &str) -> anyhow::Result<Self> {
        let mut paths = Vec::new();
        let mut args: Vec<std::ffi::OsString> = vec!["--serve".into(), "--device".into(), device.into()];
        for (i, c) in configs.iter().enumerate() {
            let path = temp_json(&format!("torch-{i}"), c)?;
            args.extend(["--config".into(), path.clone().into()]);
            paths.push(path);
        }
        for (flag, v) in [
            ("--samples", budget.samples),
            ("--iterations", budget.iterations),
            ("--elites", budget.elites),
            ("--threads", 2),
        ] {
            args.extend([flag.into(), v.to_string().into()]);
        }
        let started = ScriptWorker::start(python, &script_path(), &args);
        for p in &paths {
            let _ = std::fs::remove_file(p);
        }
        let (worker, line) = started?;
        let ready: Ready =
            serde_json::from_str(&line).with_context(|| format!("bad ready line from the torch script: {line}"))?;
        Ok(Self {
            worker,
            torch_version: ready.torch,
            threads: ready.threads,
            device: ready.device,
            models: ready.models,
        })
    }

    pub fn model(&self, name: &str) -> Option<&TorchModel> {
        self.models.iter().find(|m| m.model == name)
    }

    /// One plan of `model` on `engine` (one of [`TORCH_ENGINES`]). `Err` carries the script's
    /// one-line reason (e.g. torch.compile failing); a dead script is an error of its own.
    pub fn plan(&mut self, model: &str, engine: &str, seed: u64) -> anyhow::Result<Result<TorchPlan, String>> {
        let req = serde_json::json!({ "model": model, "engine": engine, "seed": seed });
        let line = self.worker.ask(&req, &format!("planning {model} on {engine}"))?;
        Ok(
            match serde_json::from_str(&line).with_context(|| format!("bad reply from the torch script: {line}"))? {
                Reply::Plan(p) => Ok(p),
                Reply::Error { error } => Err(error),
            },
        )
    }
}

/// Parts whose counts differ between the Rust model and the torch one, as "part: rust vs torch".
pub fn count_mismatches(rust: &BTreeMap<String, usize>, torch: &BTreeMap<String, usize>) -> Vec<String> {
    let names: std::collections::BTreeSet<&String> = rust.keys().chain(torch.keys()).collect();
    names
        .into_iter()
        .filter_map(|n| {
            let (r, t) = (rust.get(n), torch.get(n));
            (r != t).then(|| format!("{n}: {} vs {}", fmt_count(r), fmt_count(t)))
        })
        .collect()
}

/// Fails, naming every differing part, unless the torch model has our parameter counts part by
/// part and in total (so both sides time the same model).
pub fn check_counts(
    model: &str,
    ours: &BTreeMap<String, usize>,
    theirs: &BTreeMap<String, usize>,
    their_total: usize,
) -> anyhow::Result<()> {
    let mut bad = count_mismatches(ours, theirs);
    let total: usize = ours.values().sum();
    if their_total != total {
        bad.push(format!("total: {total} vs {their_total}"));
    }
    if !bad.is_empty() {
        bail!(
            "the torch reference of {model} has other parameter counts (ours vs torch): {}",
            bad.join(", ")
        );
    }
    Ok(())
}

fn fmt_count(n: Option<&usize>) -> String {
    n.map_or("absent".into(), |n| n.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;
    use fastlewm_model::{ModelKind, WorldModel};

    #[test]
    fn mismatched_counts_are_named() {
        let rust = BTreeMap::from([("encoder".to_string(), 10), ("predictor".to_string(), 5)]);
        let mut torch = rust.clone();
        assert!(count_mismatches(&rust, &torch).is_empty());
        torch.insert("predictor".into(), 6);
        torch.insert("extra".into(), 1);
        assert_eq!(
            count_mismatches(&rust, &torch),
            vec!["extra: absent vs 1".to_string(), "predictor: 5 vs 6".to_string()]
        );
        assert!(check_counts("lewm", &rust, &rust, 15).is_ok());
        let err = check_counts("lewm", &rust, &torch, 17).unwrap_err().to_string();
        assert!(
            err.contains("lewm") && err.contains("predictor: 5 vs 6") && err.contains("total: 15 vs 17"),
            "{err}"
        );
    }

    /// Runs the real script on the tiny preset (needs the reference Python: fastlewm-testkit).
    #[test]
    fn torch_reference_has_our_parameter_counts_and_plans() {
        let Some(python) = fastlewm_testkit::reference_python("import torch, numpy; torch.__version__", "torch") else {
            return;
        };
        let device = fastlewm_train::cpu_device();
        let configs: Vec<ModelConfig> = [ModelKind::Lewm, ModelKind::FastLewm]
            .into_iter()
            .map(|k| ModelConfig::preset("tiny", k, 2).unwrap())
            .collect();
        let budget = Budget {
            samples: 8,
            iterations: 2,
            elites: 3,
        };
        let mut worker = TorchWorker::start(&python, &configs, budget, "cpu").unwrap();
        for (config, name) in configs.iter().zip(["lewm", "fast-lewm"]) {
            let rust = WorldModel::new(config, &device).unwrap().parameter_counts();
            let torch = worker.model(name).unwrap().clone();
            assert_eq!(
                count_mismatches(&rust.parts, &torch.parameters),
                Vec::<String>::new(),
                "{name}"
            );
            assert_eq!(torch.total, rust.total);
            assert!(torch.flop_per_iteration > 0.0);
            let plan = worker.plan(name, "torch-eager", 1).unwrap().unwrap();
            assert!(
                plan.plan_s > 0.0 && plan.dynamics_s > 0.0 && plan.dynamics_s <= plan.plan_s,
                "{plan:?}"
            );
        }
    }
}
