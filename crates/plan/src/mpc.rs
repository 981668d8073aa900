//! Model-predictive control: plan from the current frame (CEM unless another optimiser is
//! chosen), execute the first `receding` blocks of the plan (LeWM: all H blocks, H x frameskip
//! env steps), replan from the new frame with the rest of the plan as warm start, until success
//! or budget.

use std::sync::Arc;
use std::time::{Duration, Instant};

use fastlewm_data::ActionStats;
use fastlewm_env::Env;
use fastlewm_infer::PlanningModel;

use crate::PlanError;
use crate::cem::CemConfig;
use crate::cost::{DynamicsTimer, default_hops, plan_costs};
use crate::optimiser::{Cost, Optimiser, Problem};

/// Accumulated planning time, split as in the paper's efficiency table.
#[derive(Debug, Default, Clone, Copy)]
pub struct PlanTiming {
    /// Action encoding + latent prediction inside the cost evaluations.
    pub dynamics: Duration,
    /// The whole solve: image encoding, sampling, dynamics, costs, data handling.
    pub total: Duration,
    pub plans: usize,
    /// Candidate plans whose cost was evaluated (the budget planners are compared at).
    pub candidates: usize,
}

impl PlanTiming {
    pub fn add(&mut self, other: &PlanTiming) {
        self.dynamics += other.dynamics;
        self.total += other.total;
        self.plans += other.plans;
        self.candidates += other.candidates;
    }
}

/// An optimiser over z-scored action blocks plus what it takes to turn a plan into env actions.
#[derive(Debug, Clone)]
pub struct Planner {
    pub optimiser: Arc<dyn Optimiser>,
    /// Self-consistency weight (0 = terminal cost only).
    pub beta: f32,
    /// Blocks per self-consistency hop, adding up to the horizon (the release's
    /// `action_num_blocks_per_step`; [`default_hops`]: `[2, H - 2]`).
    pub hops: Vec<usize>,
    pub frameskip: usize,
    pub stats: ActionStats,
    /// Action blocks executed per plan before replanning (`None`: all H, LeWM's protocol).
    pub receding: Option<usize>,
}

/// One solved plan: the env actions, the z-scored plan (for the next warm start) and timing.
#[derive(Debug, Clone)]
pub struct Plan {
    /// `horizon * frameskip` primitive actions in env units.
    pub actions: Vec<Vec<f32>>,
    /// `[horizon, block_dim]`, z-scored.
    pub z: Vec<f32>,
    pub timing: PlanTiming,
}

/// The widest activation row of the paper-size models (their MLPs' hidden width).
const WIDEST_LAYER: u64 = 2048;

impl Planner {
    /// LeWM's planner: CEM with `cem`.
    pub fn cem(cem: CemConfig, beta: f32, frameskip: usize, stats: ActionStats) -> Self {
        Planner::new(Arc::new(cem), beta, frameskip, stats)
    }

    /// A planner with any optimiser, LeWM's MPC (all H blocks executed) and hops.
    pub fn new(optimiser: Arc<dyn Optimiser>, beta: f32, frameskip: usize, stats: ActionStats) -> Self {
        Planner {
            hops: default_hops(optimiser.horizon()),
            optimiser,
            beta,
            frameskip,
            stats,
            receding: None,
        }
    }

    /// Blocks executed per plan.
    pub fn executed_blocks(&self) -> usize {
        self.receding.unwrap_or(self.horizon())
    }

    /// Refuses a planner no plan can use: the optimiser's own budget check, and a
    /// self-consistency weight that is not a finite number >= 0.
    pub fn check(&self) -> Result<(), PlanError> {
        self.optimiser.check().map_err(PlanError::Unsupported)?;
        if !(self.beta.is_finite() && self.beta >= 0.0) {
            return Err(PlanError::Unsupported(format!(
                "the self-consistency weight is {}: it must be a finite number >= 0",
                self.beta
            )));
        }
        if self.optimiser.needs_gradients() && self.beta != 0.0 {
            return Err(PlanError::Unsupported(format!(
                "--planner {} descends the terminal cost only: the self-consistency weight must be 0 (got {})",
                self.optimiser.name(),
                self.beta
            )));
        }
        if let Some(k) = self.receding
            && !(1..=self.horizon()).contains(&k)
        {
            return Err(PlanError::Unsupported(format!(
                "a receding horizon of {k} blocks: it must be between 1 and the horizon, {}",
                self.horizon()
            )));
        }
        let need = self.batch_bytes();
        if let Some(have) = fastlewm_data::memory::available_memory()
            && need > have
        {
            return Err(PlanError::Unsupported(format!(
                "{} candidates per iteration would need about {} (actions and the model's \
                 activations), more than the {} available: use fewer samples",
                self.optimiser.batch(),
                fastlewm_data::memory::gib(need),
                fastlewm_data::memory::gib(have)
            )));
        }
        Ok(())
    }

    /// What one cost call holds, estimated: per candidate and action block its actions and
    /// a few activation rows of the widest layer (2048 wide in the paper's models), in f32.
    fn batch_bytes(&self) -> u64 {
        let block_dim = (self.frameskip * self.stats.dim()) as u64;
        let per_candidate = self.horizon() as u64 * (block_dim + 4 * WIDEST_LAYER) * 4;
        (self.optimiser.batch() as u64).saturating_mul(per_candidate)
    }

    /// Action blocks per plan (H).
    pub fn horizon(&self) -> usize {
        self.optimiser.horizon()
    }

    pub fn action_dim(&self) -> usize {
        self.stats.dim()
    }

    /// Plans from `frame` (`[S, S, 3]`) toward the goal latent, cold; returns the plan's
    /// primitive actions in env units (`horizon * frameskip` of them) and the time it took.
    pub fn plan(
        &self,
        model: &mut dyn PlanningModel,
        frame: &[u8],
        goal: &[f32],
        seed: u64,
    ) -> Result<(Vec<Vec<f32>>, PlanTiming), PlanError> {
        self.plan_from(model, frame, goal, seed, None)
            .map(|p| (p.actions, p.timing))
    }

    /// [`Planner::plan`] from a warm start (the previous plan shifted, `[horizon, block_dim]`
    /// z-scored), for the optimisers that use one.
    pub fn plan_from(
        &self,
        model: &mut dyn PlanningModel,
        frame: &[u8],
        goal: &[f32],
        seed: u64,
        warm: Option<&[f32]>,
    ) -> Result<Plan, PlanError> {
        self.check()?;
        let a = self.action_dim();
        let block = self.frameskip * a;
        if model.block_dim() != block {
            return Err(PlanError::Mismatch(format!(
                "model takes action blocks of {} values, the planner makes {block} ({} x {a})",
                model.block_dim(),
                self.frameskip
            )));
        }
        let t0 = Instant::now();
        let z0 = model.encode(frame, 1)?;
        // No success rate from a model whose latents are not numbers: every cost would be NaN.
        if !z0.iter().chain(goal).all(|v| v.is_finite()) {
            return Err(PlanError::Mismatch(
                "the model's latent of the frame or the goal is not finite (NaN or infinite): the weights or the frames are damaged"
                    .into(),
            ));
        }
        if self.optimiser.needs_gradients() && !model.has_gradients() {
            return Err(PlanError::Unsupported(format!(
                "--planner {} descends gradients, which the {} model on this engine cannot give",
                self.optimiser.name(),
                model.names().0
            )));
        }
        let problem = Problem {
            block_dim: block,
            action_dim: a,
            seed,
            warm,
        };
        let mut cost = ModelCost {
            model,
            z0: &z0,
            goal,
            planner: self,
            timer: DynamicsTimer::default(),
            candidates: 0,
            failure: None,
        };
        let result = self.optimiser.solve(&problem, &mut cost);
        if let Some(e) = cost.failure {
            return Err(e);
        }
        let (timer, candidates) = (cost.timer, cost.candidates);
        let actions = result
            .plan
            .chunks_exact(a)
            .map(|z| {
                let mut raw = z.to_vec();
                self.stats.denormalise(&mut raw);
                raw
            })
            .collect();
        Ok(Plan {
            actions,
            z: result.plan,
            timing: PlanTiming {
                dynamics: timer.total,
                total: t0.elapsed(),
                plans: 1,
                candidates,
            },
        })
    }

    /// The warm start after executing `executed` blocks of plan `z`: the rest moved to the
    /// front, zeros (the prior mean) after it.
    pub fn shifted(&self, z: &[f32], executed: usize) -> Vec<f32> {
        let block = self.frameskip * self.action_dim();
        let mut warm = vec![0f32; z.len()];
        let keep = z.len().saturating_sub(executed * block);
        warm[..keep].copy_from_slice(&z[z.len() - keep..]);
        warm
    }
}

/// The planner's cost as an optimiser sees it: [`plan_costs`] of the model from the current
/// latent, timed and counted; the first error is kept and every later cost is +inf.
struct ModelCost<'a> {
    model: &'a mut dyn PlanningModel,
    z0: &'a [f32],
    goal: &'a [f32],
    planner: &'a Planner,
    timer: DynamicsTimer,
    candidates: usize,
    failure: Option<PlanError>,
}

impl Cost for ModelCost<'_> {
    fn cost(&mut self, cands: &[f32], n: usize) -> Vec<f32> {
        self.candidates += n;
        let p = self.planner;
        let costs = plan_costs(
            self.model,
            self.z0,
            self.goal,
            cands,
            n,
            p.horizon(),
            p.beta,
            &p.hops,
            &mut self.timer,
        );
        costs.unwrap_or_else(|e| {
            self.failure.get_or_insert(e);
            vec![f32::INFINITY; n]
        })
    }

    /// The terminal cost's gradients (the planner refuses self-consistency with a gradient
    /// optimiser, so the terminal cost is the whole cost).
    fn cost_grad(&mut self, cands: &[f32], n: usize) -> Option<(Vec<f32>, Vec<f32>)> {
        self.candidates += n;
        let t0 = Instant::now();
        let r = self
            .model
            .terminal_cost_gradient(self.z0, self.goal, cands, n, self.planner.horizon());
        self.timer.total += t0.elapsed();
        self.timer.calls += 1;
        match r {
            Ok(v) => Some(v),
            Err(e) => {
                self.failure.get_or_insert(e.into());
                None
            }
        }
    }
}

/// How one MPC episode went.
#[derive(Debug, Clone, Copy)]
pub struct EpisodeOutcome {
    pub success: bool,
    /// Env steps executed (stops at the first success).
    pub steps: usize,
    pub timing: PlanTiming,
}

/// The goal of an episode: its image (what the model sees) and its state (what the env's
/// success test compares against).
#[derive(Debug, Clone, Copy)]
pub struct Goal<'a> {
    pub frame: &'a [u8],
    pub state: &'a [f32],
}

/// Sees an episode's frames: (env steps taken, frame).
pub type OnFrame<'a> = &'a mut dyn FnMut(usize, &[u8]);

/// Runs MPC in `env` (already set to the start state and goal) for at most `budget` env
/// steps; success if the env's test against the goal state holds after any step. `on_frame`,
/// when given, sees the frame after every env step (and the start's), with the steps taken:
/// the episode's video. Without it nothing is rendered beyond what planning needs.
pub fn run_episode(
    model: &mut dyn PlanningModel,
    planner: &Planner,
    env: &mut dyn Env,
    target: Goal<'_>,
    budget: usize,
    seed: u64,
    mut on_frame: Option<OnFrame>,
) -> Result<EpisodeOutcome, PlanError> {
    let s = model.image_size();
    let mut timing = PlanTiming::default();
    let t0 = Instant::now();
    let goal = model.encode(target.frame, 1)?;
    timing.total += t0.elapsed();
    let mut steps = 0;
    let mut replan = 0u64;
    let mut warm: Option<Vec<f32>> = None;
    let executed = planner.executed_blocks();
    while steps < budget {
        let frame = env.render(s, s);
        if steps == 0
            && let Some(f) = on_frame.as_mut()
        {
            f(0, &frame.data);
        }
        let plan = planner.plan_from(model, &frame.data, &goal, seed.wrapping_add(replan), warm.as_deref())?;
        timing.add(&plan.timing);
        replan += 1;
        warm = Some(planner.shifted(&plan.z, executed));
        for a in plan.actions.into_iter().take(executed * planner.frameskip) {
            if steps == budget {
                break;
            }
            env.step(&a)?;
            steps += 1;
            if let Some(f) = on_frame.as_mut() {
                f(steps, &env.render(s, s).data);
            }
            if env.is_success(&env.state(), target.state) {
                return Ok(EpisodeOutcome {
                    success: true,
                    steps,
                    timing,
                });
            }
        }
    }
    Ok(EpisodeOutcome {
        success: false,
        steps,
        timing,
    })
}
