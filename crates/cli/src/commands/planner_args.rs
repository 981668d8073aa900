//! The planner flags of `eval` (and what `demo` / `suite` pass): which optimiser, its budget and
//! settings, and the MPC's receding horizon. A setting of another optimiser than the chosen one
//! is an error, so a typo'd `--planner` never silently runs CEM with the flags ignored.

use std::sync::Arc;

use fastlewm_data::ActionStats;
use fastlewm_plan::{CemConfig, GradConfig, IcemConfig, MppiConfig, Optimiser, Planner};

#[derive(clap::Args, Clone, Debug, PartialEq)]
pub struct PlannerArgs {
    /// The optimiser: `cem` (LeWM's, the default), `icem` (Pinneri et al. 2020: coloured
    /// noise, kept elites, population decay), `mppi` (softmax-weighted averaging) or `grad`
    /// (Adam through the model's gradients; `--cem-iterations` > 0 makes it a CEM hybrid).
    #[arg(long, default_value = "cem", value_parser = ["cem", "icem", "mppi", "grad"])]
    pub planner: String,
    /// Candidates per iteration (iCEM: in the first iteration).
    #[arg(long, default_value_t = 300)]
    pub samples: usize,
    /// Iterations per plan (default: CEM 30, iCEM 10, MPPI 30).
    #[arg(long)]
    pub iterations: Option<usize>,
    /// Elites: CEM's and iCEM's refit set, MPPI's softmax set (0 = all samples).
    #[arg(long, default_value_t = 30)]
    pub elites: usize,
    /// Action blocks executed per plan before replanning (default: all of the horizon, LeWM's
    /// protocol); the rest of the plan warm-starts iCEM and MPPI.
    #[arg(long)]
    pub receding_horizon: Option<usize>,
    /// iCEM: exponent of the noise spectrum 1/f^beta over time (default 2; 0 = white).
    #[arg(long)]
    pub noise_exponent: Option<f32>,
    /// iCEM: share of the elites kept into the next iteration (default 0.3).
    #[arg(long)]
    pub keep_elites: Option<f32>,
    /// iCEM: population decay per iteration (default 1.25).
    #[arg(long)]
    pub decay: Option<f32>,
    /// iCEM: momentum of the mean and std (default 0.1).
    #[arg(long)]
    pub momentum: Option<f32>,
    /// MPPI: softmax temperature in cost units (default 0.5).
    #[arg(long)]
    pub temperature: Option<f32>,
    /// MPPI: noise std in z-scored action units (default 1).
    #[arg(long)]
    pub noise_std: Option<f32>,
    /// grad: plans descended side by side (default 16). (`--starts` is eval's start set.)
    #[arg(id = "grad_starts", long = "grad-starts")]
    pub starts: Option<usize>,
    /// grad: Adam steps (default 30).
    #[arg(long)]
    pub steps: Option<usize>,
    /// grad: Adam's step size in z-scored action units (default 0.1).
    #[arg(long)]
    pub lr: Option<f32>,
    /// grad: each value is kept within +-clip z-scored units (default 3).
    #[arg(long)]
    pub clip: Option<f32>,
    /// grad: CEM iterations before the descent, with --samples and --elites (default 0).
    #[arg(long)]
    pub cem_iterations: Option<usize>,
}

impl PlannerArgs {
    /// LeWM's CEM with `(samples, iterations, elites)`.
    pub fn cem(samples: usize, iterations: usize, elites: usize) -> Self {
        PlannerArgs {
            planner: "cem".into(),
            samples,
            iterations: Some(iterations),
            elites,
            receding_horizon: None,
            noise_exponent: None,
            keep_elites: None,
            decay: None,
            momentum: None,
            temperature: None,
            noise_std: None,
            starts: None,
            steps: None,
            lr: None,
            clip: None,
            cem_iterations: None,
        }
    }

    /// Settings given for an optimiser other than the chosen one.
    fn foreign_flags(&self) -> Vec<&'static str> {
        let icem = [
            ("--noise-exponent", self.noise_exponent.is_some()),
            ("--keep-elites", self.keep_elites.is_some()),
            ("--decay", self.decay.is_some()),
            ("--momentum", self.momentum.is_some()),
        ];
        let mppi = [
            ("--temperature", self.temperature.is_some()),
            ("--noise-std", self.noise_std.is_some()),
        ];
        let grad = [
            ("--grad-starts", self.starts.is_some()),
            ("--steps", self.steps.is_some()),
            ("--lr", self.lr.is_some()),
            ("--clip", self.clip.is_some()),
            ("--cem-iterations", self.cem_iterations.is_some()),
        ];
        let mut foreign = Vec::new();
        if self.planner != "icem" {
            foreign.extend(icem.iter().filter(|f| f.1).map(|f| f.0));
        }
        if self.planner != "mppi" {
            foreign.extend(mppi.iter().filter(|f| f.1).map(|f| f.0));
        }
        if self.planner != "grad" {
            foreign.extend(grad.iter().filter(|f| f.1).map(|f| f.0));
        } else if self.iterations.is_some() {
            foreign.push("--iterations");
        }
        foreign
    }

    /// The optimiser these flags choose, its budget checked.
    pub fn optimiser(&self) -> anyhow::Result<Arc<dyn Optimiser>> {
        let foreign = self.foreign_flags();
        if !foreign.is_empty() {
            anyhow::bail!(
                "{} {} not a setting of --planner {} (iCEM: --noise-exponent --keep-elites --decay --momentum; MPPI: --temperature --noise-std; grad: --grad-starts --steps --lr --clip --cem-iterations)",
                foreign.join(" "),
                if foreign.len() == 1 { "is" } else { "are" },
                self.planner
            );
        }
        let o: Arc<dyn Optimiser> = match self.planner.as_str() {
            "cem" => {
                let d = CemConfig::default();
                Arc::new(CemConfig {
                    samples: self.samples,
                    iterations: self.iterations.unwrap_or(d.iterations),
                    elites: self.elites,
                    ..d
                })
            }
            "icem" => {
                let d = IcemConfig::default();
                Arc::new(IcemConfig {
                    samples: self.samples,
                    iterations: self.iterations.unwrap_or(d.iterations),
                    elites: self.elites,
                    noise_exponent: self.noise_exponent.unwrap_or(d.noise_exponent),
                    keep_elites: self.keep_elites.unwrap_or(d.keep_elites),
                    decay: self.decay.unwrap_or(d.decay),
                    momentum: self.momentum.unwrap_or(d.momentum),
                    ..d
                })
            }
            "mppi" => {
                let d = MppiConfig::default();
                Arc::new(MppiConfig {
                    samples: self.samples,
                    iterations: self.iterations.unwrap_or(d.iterations),
                    elites: self.elites,
                    temperature: self.temperature.unwrap_or(d.temperature),
                    noise_std: self.noise_std.unwrap_or(d.noise_std),
                    ..d
                })
            }
            "grad" => {
                let d = GradConfig::default();
                Arc::new(GradConfig {
                    starts: self.starts.unwrap_or(d.starts),
                    steps: self.steps.unwrap_or(d.steps),
                    lr: self.lr.unwrap_or(d.lr),
                    clip: self.clip.unwrap_or(d.clip),
                    cem_iterations: self.cem_iterations.unwrap_or(d.cem_iterations),
                    cem_samples: self.samples,
                    cem_elites: self.elites,
                    ..d
                })
            }
            other => anyhow::bail!("unknown planner `{other}` (known: cem, icem, mppi, grad)"),
        };
        o.check().map_err(|m| anyhow::anyhow!(m))?;
        Ok(o)
    }

    /// The MPC planner: the optimiser, self-consistency weight `beta` and receding horizon.
    pub fn planner(&self, beta: f32, frameskip: usize, stats: ActionStats) -> anyhow::Result<Planner> {
        let mut p = Planner::new(self.optimiser()?, beta, frameskip, stats);
        p.receding = self.receding_horizon;
        p.check()?;
        Ok(p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        p: PlannerArgs,
    }

    fn parse(args: &[&str]) -> PlannerArgs {
        Cli::try_parse_from(std::iter::once("x").chain(args.iter().copied()))
            .unwrap()
            .p
    }

    #[test]
    fn defaults_are_lewms_cem() {
        let o = parse(&[]).optimiser().unwrap();
        assert_eq!(o.name(), "cem");
        assert_eq!(
            o.settings(),
            PlannerArgs::cem(300, 30, 30).optimiser().unwrap().settings()
        );
        assert_eq!(o.settings()["iterations"], 30);
    }

    #[test]
    fn each_planner_gets_its_settings_and_defaults() {
        let o = parse(&["--planner", "icem", "--noise-exponent", "1.5"])
            .optimiser()
            .unwrap();
        assert_eq!((o.name(), o.settings()["iterations"].as_u64()), ("icem", Some(10)));
        assert_eq!(o.settings()["noise_exponent"], 1.5);
        let o = parse(&["--planner", "mppi", "--temperature", "0.1", "--iterations", "5"])
            .optimiser()
            .unwrap();
        assert_eq!(o.settings()["iterations"], 5);
        assert!((o.settings()["temperature"].as_f64().unwrap() - 0.1).abs() < 1e-6);
    }

    #[test]
    fn settings_of_another_planner_and_bad_values_are_errors() {
        let e = parse(&["--temperature", "0.1"]).optimiser().unwrap_err().to_string();
        assert!(e.starts_with("--temperature is not a setting of --planner cem"), "{e}");
        let e = parse(&["--planner", "mppi", "--temperature=-1"])
            .optimiser()
            .unwrap_err()
            .to_string();
        assert!(e.contains("temperature is -1"), "{e}");
        assert!(Cli::try_parse_from(["x", "--planner", "grad2"]).is_err());
        let e = parse(&["--planner", "grad", "--iterations", "3"])
            .optimiser()
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("--iterations is not a setting of --planner grad"), "{e}");
        let o = parse(&[
            "--planner",
            "grad",
            "--cem-iterations",
            "3",
            "--samples",
            "64",
            "--lr",
            "0.05",
        ])
        .optimiser()
        .unwrap();
        assert!(o.needs_gradients());
        assert_eq!(
            (
                o.settings()["cem_iterations"].as_u64(),
                o.settings()["cem_samples"].as_u64()
            ),
            (Some(3), Some(64))
        );
    }
}
