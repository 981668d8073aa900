//! `_fastlewm.Model`: a run's world model on one engine, with numpy arrays in and out and the
//! GIL released while it computes. The Python class `fastlewm.WorldModel` wraps it with the
//! stable-worldmodel conventions (python/fastlewm/model.py).

use std::path::PathBuf;
use std::time::Instant;

use numpy::{PyArray1, PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use fastlewm_engine::{EngineKind, Precision, planning_model};
use fastlewm_infer::PlanningModel;
use fastlewm_model::{DeviceChoice, WorldModel};
use fastlewm_plan::cem::{CemConfig, solve_from_mean};
use fastlewm_plan::cost::{DynamicsTimer, check_hops, default_hops, plan_costs};
use fastlewm_plan::{IcemConfig, MppiConfig, Optimiser, PlanError, Problem};
use fastlewm_train::{RunConfig, RunDir, cpu_device};

use crate::errors::{core_error, infer_error, require_dir, value_error};

/// Lets a `&mut` to the model cross into [`Python::detach`]. Sound because the class is
/// `unsendable` (only its creating thread ever touches it) and `detach` runs its closure on
/// the calling thread before it returns: nothing is moved to another thread.
struct OnThisThread<T>(T);
// SAFETY: see the type's comment; the value never leaves the thread that owns the model.
unsafe impl<T> Send for OnThisThread<T> {}

/// A trained (or imported) run loaded for planning.
#[pyclass(unsendable, module = "fastlewm._fastlewm")]
pub struct Model {
    inner: Box<dyn PlanningModel>,
    run: RunConfig,
    engine: &'static str,
    device: String,
    dir: PathBuf,
}

impl Model {
    /// Runs `f` on the model with the GIL released.
    fn detached<R: Send>(&mut self, py: Python<'_>, f: impl FnOnce(&mut dyn PlanningModel) -> R + Send) -> R {
        let model = OnThisThread(&mut self.inner);
        py.detach(move || {
            let model = model;
            f(model.0.as_mut())
        })
    }

    fn latent(&self, a: &PyReadonlyArrayDyn<'_, f32>, what: &str) -> PyResult<Vec<f32>> {
        let d = self.inner.latent_dim();
        let v = contiguous(a, what)?;
        if v.len() != d {
            return Err(value_error(format!(
                "{what} has shape {:?}: the model's latents have {d} values",
                a.shape()
            )));
        }
        Ok(v.to_vec())
    }

    /// Candidates `[n, horizon, block_dim]`, checked against the model's block length.
    fn candidates<'a>(&self, c: &'a PyReadonlyArrayDyn<'_, f32>) -> PyResult<(&'a [f32], usize, usize)> {
        let bd = self.inner.block_dim();
        let shape = c.shape();
        if shape.len() != 3 || shape[2] != bd || shape[0] == 0 || shape[1] == 0 {
            return Err(value_error(format!(
                "action candidates of shape {shape:?}: expected [samples, horizon, {bd}] (z-scored action blocks of {} actions x {})",
                bd / self.run.action_dim.max(1),
                self.run.action_dim
            )));
        }
        Ok((contiguous(c, "action candidates")?, shape[0], shape[1]))
    }
}

/// The array's values in C order, or a `ValueError` (the Python layer makes arrays contiguous).
fn contiguous<'a, T: numpy::Element>(a: &'a PyReadonlyArrayDyn<'_, T>, what: &str) -> PyResult<&'a [T]> {
    a.as_slice()
        .map_err(|_| value_error(format!("{what} is not a C-contiguous array")))
}

fn parse<T: std::str::FromStr<Err = String>>(s: &str) -> PyResult<T> {
    s.parse().map_err(value_error)
}

/// A plan to start from, `[horizon, block_dim]` finite values, copied out of the array.
fn plan_start(
    a: Option<&PyReadonlyArrayDyn<'_, f32>>,
    what: &str,
    horizon: usize,
    bd: usize,
) -> PyResult<Option<Vec<f32>>> {
    let Some(a) = a else { return Ok(None) };
    let v = contiguous(a, what)?;
    if v.len() != horizon * bd || !v.iter().all(|x| x.is_finite()) {
        return Err(value_error(format!(
            "{what} of shape {:?}: expected [{horizon}, {bd}] finite values",
            a.shape()
        )));
    }
    Ok(Some(v.to_vec()))
}

/// Self-consistency's hops: the given ones or the release's `[2, H - 2]`, checked.
fn hops_for(model: &dyn PlanningModel, beta: f32, hops: Option<Vec<usize>>, horizon: usize) -> PyResult<Vec<usize>> {
    if !(beta.is_finite() && beta >= 0.0) {
        return Err(value_error(format!(
            "the self-consistency weight is {beta}: it must be a finite number >= 0"
        )));
    }
    let hops = hops.unwrap_or_else(|| default_hops(horizon));
    if beta != 0.0 {
        check_hops(&hops, horizon, model.blocks_per_output()).map_err(value_error)?;
    }
    Ok(hops)
}

#[pymethods]
impl Model {
    /// Loads `RUN/config.json` and `RUN/model.safetensors` onto an engine.
    #[staticmethod]
    #[pyo3(signature = (run_dir, engine=None, precision="fp32", device="cpu"))]
    fn load(py: Python<'_>, run_dir: PathBuf, engine: Option<&str>, precision: &str, device: &str) -> PyResult<Model> {
        require_dir(&run_dir, "run")?;
        // A bad FASTLEWM_ISA would end the process inside the engine: refuse it here.
        fastlewm_engine::cpu::requested().map_err(value_error)?;
        let engine: Option<EngineKind> = engine.map(parse).transpose()?;
        let precision: Precision = parse(precision)?;
        let choice: DeviceChoice = parse(device)?;
        if engine == Some(EngineKind::Fused) && matches!(choice, DeviceChoice::Wgpu(_)) {
            return Err(value_error(format!(
                "engine 'fused' runs on the CPU only: use engine='burn' (the default off the CPU) with device='{choice}'"
            )));
        }
        let dir = run_dir.clone();
        let loaded = py.detach(move || -> Result<_, String> {
            let rd = RunDir::new(&dir);
            let run = rd.read_config().map_err(|e| e.to_string())?;
            let model = WorldModel::load(&run.model, &rd.weights(), &cpu_device()).map_err(|e| e.to_string())?;
            let device = fastlewm_model::device::open(choice)?;
            let kind = engine.unwrap_or(if device.is_cpu() {
                EngineKind::Fused
            } else {
                EngineKind::Burn
            });
            let model = planning_model(model, kind, precision, &device.device).map_err(|e| e.to_string())?;
            Ok((OnThisThread(model), run, kind.name(precision), device.description))
        });
        let (model, run, engine, device) = loaded.map_err(core_error)?;
        Ok(Model {
            inner: model.0,
            run,
            engine,
            device,
            dir: run_dir,
        })
    }

    /// Latents `[n, D]` of `n` uint8 frames `[n, S, S, 3]`.
    fn encode<'py>(
        &mut self,
        py: Python<'py>,
        frames: PyReadonlyArrayDyn<'py, u8>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let s = self.inner.image_size();
        let shape = frames.shape().to_vec();
        if shape.len() != 4 || shape[1] != s || shape[2] != s || shape[3] != 3 || shape[0] == 0 {
            return Err(value_error(format!(
                "frames of shape {shape:?}: the model encodes uint8 frames [n, {s}, {s}, 3]"
            )));
        }
        let data = contiguous(&frames, "frames")?;
        let n = shape[0];
        let z = self.detached(py, |m| m.encode(data, n)).map_err(infer_error)?;
        let d = self.inner.latent_dim();
        PyArray1::from_vec(py, z).reshape(vec![n, d])
    }

    /// Every predicted latent `[batch, outputs, D]` of action blocks `[batch, nblocks, block_dim]`
    /// from latents `z` (`[D]`, `[1, D]` broadcast, or `[batch, D]`).
    fn predict<'py>(
        &mut self,
        py: Python<'py>,
        z: PyReadonlyArrayDyn<'py, f32>,
        blocks: PyReadonlyArrayDyn<'py, f32>,
    ) -> PyResult<Bound<'py, PyArrayDyn<f32>>> {
        let d = self.inner.latent_dim();
        let (cands, batch, nblocks) = self.candidates(&blocks)?;
        let zs = contiguous(&z, "z")?;
        if zs.len() != d && zs.len() != batch * d {
            return Err(value_error(format!(
                "z of shape {:?} for {batch} candidates: expected [{d}], [1, {d}] or [{batch}, {d}]",
                z.shape()
            )));
        }
        let per = self.inner.blocks_per_output();
        if nblocks % per != 0 {
            return Err(value_error(format!(
                "{nblocks} action blocks: this model predicts one latent per {per} blocks"
            )));
        }
        let out = self
            .detached(py, |m| m.predict(zs, cands, batch, nblocks))
            .map_err(infer_error)?;
        PyArray1::from_vec(py, out).reshape(vec![batch, nblocks / per, d])
    }

    /// The planner's costs `[n]` of candidates `[n, H, block_dim]` from latent `z0` toward
    /// `goal` (both `[D]`): `plan_costs`, the function CEM minimises in `eval`.
    #[pyo3(signature = (z0, goal, candidates, beta=0.0, hops=None))]
    fn costs<'py>(
        &mut self,
        py: Python<'py>,
        z0: PyReadonlyArrayDyn<'py, f32>,
        goal: PyReadonlyArrayDyn<'py, f32>,
        candidates: PyReadonlyArrayDyn<'py, f32>,
        beta: f32,
        hops: Option<Vec<usize>>,
    ) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let (z0, goal) = (self.latent(&z0, "z0")?, self.latent(&goal, "goal")?);
        let (cands, n, horizon) = self.candidates(&candidates)?;
        let hops = hops_for(self.inner.as_ref(), beta, hops, horizon)?;
        let costs = self
            .detached(py, |m| {
                plan_costs(
                    m,
                    &z0,
                    &goal,
                    cands,
                    n,
                    horizon,
                    beta,
                    &hops,
                    &mut DynamicsTimer::default(),
                )
            })
            .map_err(plan_error)?;
        Ok(PyArray1::from_vec(py, costs))
    }

    /// LeWM's CEM from latent `z0` toward `goal`, entirely in Rust: returns a dict with the
    /// plan (`[horizon, block_dim]`, z-scored), each iteration's best cost, the last
    /// iteration's candidates and costs, and the time in the dynamics and in the whole solve.
    #[pyo3(signature = (z0, goal, *, samples=300, iterations=30, elites=30, horizon=5, init_std=1.0, seed=0, beta=0.0, hops=None, init_mean=None))]
    #[allow(clippy::too_many_arguments)]
    fn plan<'py>(
        &mut self,
        py: Python<'py>,
        z0: PyReadonlyArrayDyn<'py, f32>,
        goal: PyReadonlyArrayDyn<'py, f32>,
        samples: usize,
        iterations: usize,
        elites: usize,
        horizon: usize,
        init_std: f32,
        seed: u64,
        beta: f32,
        hops: Option<Vec<usize>>,
        init_mean: Option<PyReadonlyArrayDyn<'py, f32>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let cfg = CemConfig {
            samples,
            iterations,
            elites,
            horizon,
            init_std,
        };
        cfg.check().map_err(value_error)?;
        if !(init_std.is_finite() && init_std > 0.0) {
            return Err(value_error(format!(
                "init_std is {init_std}: it must be a finite number > 0"
            )));
        }
        let (z0, goal) = (self.latent(&z0, "z0")?, self.latent(&goal, "goal")?);
        let bd = self.inner.block_dim();
        let hops = hops_for(self.inner.as_ref(), beta, hops, horizon)?;
        let dim = horizon * bd;
        let mean = plan_start(init_mean.as_ref(), "init_mean", horizon, bd)?.unwrap_or_else(|| vec![0f32; dim]);
        let run = self.detached(py, move |m| {
            let t0 = Instant::now();
            let mut timer = DynamicsTimer::default();
            let mut failure: Option<PlanError> = None;
            let mut last = (Vec::new(), Vec::new());
            let (solution, _) = solve_from_mean(&cfg, bd, seed, mean, |c, n| {
                let costs = plan_costs(m, &z0, &goal, c, n, horizon, beta, &hops, &mut timer).unwrap_or_else(|e| {
                    failure.get_or_insert(e);
                    vec![f32::INFINITY; n]
                });
                last = (c.to_vec(), costs.clone());
                costs
            });
            match failure {
                Some(e) => Err(e),
                None => Ok((solution, last, timer.total.as_secs_f64(), t0.elapsed().as_secs_f64())),
            }
        });
        let (solution, (cands, costs), dynamics_s, total_s) = run.map_err(plan_error)?;
        let out = PyDict::new(py);
        out.set_item(
            "plan",
            PyArray1::from_vec(py, solution.plan).reshape(vec![horizon, bd])?,
        )?;
        out.set_item("best_cost", PyArray1::from_vec(py, solution.best_cost))?;
        out.set_item(
            "last_candidates",
            PyArray1::from_vec(py, cands).reshape(vec![samples, horizon, bd])?,
        )?;
        out.set_item("last_costs", PyArray1::from_vec(py, costs))?;
        out.set_item("dynamics_s", dynamics_s)?;
        out.set_item("total_s", total_s)?;
        Ok(out)
    }

    /// Any of the planner's optimisers (`cem`, `icem`, `mppi`; docs/planners.md) from latent
    /// `z0` toward `goal`, settings given as JSON over the optimiser's defaults (e.g.
    /// `{"samples": 300, "iterations": 10}`); `warm` (`[horizon, block_dim]`) is the warm start
    /// the optimisers that use one start from. Returns a dict with the plan, each iteration's
    /// best cost, the candidates evaluated and the dynamics and solve times.
    #[pyo3(signature = (planner, settings, z0, goal, *, seed=0, beta=0.0, hops=None, warm=None))]
    #[allow(clippy::too_many_arguments)]
    fn optimise<'py>(
        &mut self,
        py: Python<'py>,
        planner: &str,
        settings: Option<&str>,
        z0: PyReadonlyArrayDyn<'py, f32>,
        goal: PyReadonlyArrayDyn<'py, f32>,
        seed: u64,
        beta: f32,
        hops: Option<Vec<usize>>,
        warm: Option<PyReadonlyArrayDyn<'py, f32>>,
    ) -> PyResult<Bound<'py, PyDict>> {
        let optimiser = optimiser_from(planner, settings.unwrap_or("{}"))?;
        optimiser.check().map_err(value_error)?;
        let horizon = optimiser.horizon();
        let (z0, goal) = (self.latent(&z0, "z0")?, self.latent(&goal, "goal")?);
        let bd = self.inner.block_dim();
        let action_dim = self.run.action_dim;
        let hops = hops_for(self.inner.as_ref(), beta, hops, horizon)?;
        let warm = plan_start(warm.as_ref(), "warm", horizon, bd)?;
        let run = self.detached(py, move |m| {
            let t0 = Instant::now();
            let mut timer = DynamicsTimer::default();
            let mut failure: Option<PlanError> = None;
            let mut candidates = 0usize;
            let problem = Problem {
                block_dim: bd,
                action_dim,
                seed,
                warm: warm.as_deref(),
            };
            let mut cost = |c: &[f32], n: usize| {
                candidates += n;
                plan_costs(m, &z0, &goal, c, n, horizon, beta, &hops, &mut timer).unwrap_or_else(|e| {
                    failure.get_or_insert(e);
                    vec![f32::INFINITY; n]
                })
            };
            let solution = optimiser.solve(&problem, &mut cost);
            match failure {
                Some(e) => Err(e),
                None => Ok((
                    solution,
                    candidates,
                    timer.total.as_secs_f64(),
                    t0.elapsed().as_secs_f64(),
                )),
            }
        });
        let (solution, candidates, dynamics_s, total_s) = run.map_err(plan_error)?;
        let out = PyDict::new(py);
        out.set_item(
            "plan",
            PyArray1::from_vec(py, solution.plan).reshape(vec![horizon, bd])?,
        )?;
        out.set_item("best_cost", PyArray1::from_vec(py, solution.best_cost))?;
        out.set_item("candidates", candidates)?;
        out.set_item("dynamics_s", dynamics_s)?;
        out.set_item("total_s", total_s)?;
        Ok(out)
    }

    /// `(model, variant)`, e.g. `("fast-lewm", "full")`.
    #[getter]
    fn names(&self) -> (&'static str, &'static str) {
        self.inner.names()
    }
    #[getter]
    fn env(&self) -> String {
        self.run.env.clone()
    }
    #[getter]
    fn image_size(&self) -> usize {
        self.inner.image_size()
    }
    #[getter]
    fn latent_dim(&self) -> usize {
        self.inner.latent_dim()
    }
    #[getter]
    fn action_dim(&self) -> usize {
        self.run.action_dim
    }
    #[getter]
    fn block_dim(&self) -> usize {
        self.inner.block_dim()
    }
    #[getter]
    fn blocks_per_output(&self) -> usize {
        self.inner.blocks_per_output()
    }
    /// Sequential model calls per candidate for a horizon of `blocks` (LeWM 5, Fast-LeWM 1).
    fn model_calls_per_candidate(&self, blocks: usize) -> usize {
        self.inner.model_calls_per_candidate(blocks)
    }
    #[getter]
    fn engine(&self) -> &'static str {
        self.engine
    }
    #[getter]
    fn device(&self) -> String {
        self.device.clone()
    }
    #[getter]
    fn run_dir(&self) -> PathBuf {
        self.dir.clone()
    }
    /// The run's config.json as a JSON string.
    #[getter]
    fn config_json(&self) -> PyResult<String> {
        serde_json::to_string(&self.run).map_err(core_error)
    }
    /// Per-coordinate mean of the actions the run was trained on (`[A]`).
    #[getter]
    fn action_mean<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f32>> {
        PyArray1::from_vec(py, self.run.action_stats.mean.clone())
    }
    /// Per-coordinate std of the actions the run was trained on (`[A]`).
    #[getter]
    fn action_std<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f32>> {
        PyArray1::from_vec(py, self.run.action_stats.std.clone())
    }
}

/// A sampling optimiser by name with its defaults overlaid by the JSON object `settings`
/// (an unknown or mistyped setting is a `ValueError` naming it).
fn optimiser_from(planner: &str, settings: &str) -> PyResult<Box<dyn Optimiser>> {
    fn overlay<T: serde::Serialize + serde::de::DeserializeOwned>(
        base: T,
        planner: &str,
        settings: &str,
    ) -> PyResult<T> {
        let given: serde_json::Value =
            serde_json::from_str(settings).map_err(|e| value_error(format!("{planner} settings: {e}")))?;
        let serde_json::Value::Object(given) = given else {
            return Err(value_error(format!("{planner} settings must be a JSON object")));
        };
        let mut merged = serde_json::to_value(base).map_err(core_error)?;
        let fields = merged.as_object_mut().expect("a settings struct is an object");
        for (k, v) in given {
            if !fields.contains_key(&k) {
                let known: Vec<&str> = fields.keys().map(String::as_str).collect();
                return Err(value_error(format!(
                    "'{k}' is not a setting of the {planner} planner (its settings: {})",
                    known.join(", ")
                )));
            }
            fields.insert(k, v);
        }
        serde_json::from_value(merged).map_err(|e| value_error(format!("{planner} settings: {e}")))
    }
    Ok(match planner {
        "cem" => Box::new(overlay(CemConfig::default(), planner, settings)?),
        "icem" => Box::new(overlay(IcemConfig::default(), planner, settings)?),
        "mppi" => Box::new(overlay(MppiConfig::default(), planner, settings)?),
        other => {
            return Err(value_error(format!(
                "unknown planner '{other}' (known here: cem, icem, mppi; gradient planning needs a model with a backward pass, which the Python API does not load)"
            )));
        }
    })
}

/// A planner error: settings and shapes are `ValueError`, the rest `FastlewmError`.
fn plan_error(e: PlanError) -> PyErr {
    match e {
        PlanError::Infer(fastlewm_infer::InferError::Shape(_)) | PlanError::Unsupported(_) | PlanError::Mismatch(_) => {
            value_error(e)
        }
        other => core_error(other),
    }
}
