//! `ropetrick._ropetrick`: the Rust side of the Python package. A thin binding of the tch-free
//! crates: [`Task`] is the printing task a job spec describes (the `setup` crate builds it
//! exactly as a worker does), stepped with the GIL released; `simulate`, `load_target` and
//! `metrics` are the CLI's commands as functions. Documents cross as JSON text, which the
//! Python side (`python/ropetrick/`) turns into dicts; every bad input raises `ValueError`
//! whose message starts with the field it names.

use jobs::JobSpec;
use pattern::metrics::MetricOptions;
use pattern::{Normalisation, Polyline};
use printing::baselines::{self, Baseline};
use printing::reference::{Plan, TangentReference};
use printing::refine::Refine;
use printing::residual::ResidualEnv;
use printing::{Environment, EpisodeEnd, PrintingEnv};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;

fn value_error(field: &str, reason: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(format!("{field}: {reason}"))
}

/// The environment a task steps: the paper's velocities, or a residual on a base plan.
#[derive(Clone)]
enum Stepper {
    Absolute(Box<PrintingEnv>),
    Residual(Box<ResidualEnv>),
}

impl Stepper {
    fn printing(&self) -> &PrintingEnv {
        match self {
            Stepper::Absolute(env) => env.as_ref(),
            Stepper::Residual(env) => env.inner(),
        }
    }

    fn environment(&mut self) -> &mut dyn Environment {
        match self {
            Stepper::Absolute(env) => env.as_mut(),
            Stepper::Residual(env) => env.as_mut(),
        }
    }
}

/// The printing task of one job spec: stabilised once at construction (the thread coils, the
/// nozzle leads in until the trace is straight); every episode restarts from that state.
#[pyclass(module = "ropetrick._ropetrick")]
#[derive(Clone)]
struct Task {
    stepper: Stepper,
    reference: TangentReference,
    follow_speed_m_s: f64,
    spec_json: String,
    dof: Vec<&'static str>,
}

#[pymethods]
impl Task {
    /// Builds the task of `spec_json` (a job spec as `POST /api/jobs` takes it). With
    /// `training.action: "residual"` and `training.base: "refine"` (the defaults) the base plan
    /// is refined first, which takes as long as a job's refine phase.
    #[new]
    fn new(py: Python<'_>, spec_json: &str) -> PyResult<Self> {
        let spec = JobSpec::from_json(spec_json)
            .and_then(JobSpec::normalised)
            .map_err(|e| value_error(&e.field, e.reason))?;
        let setup = setup::task_setup(&spec).map_err(|e| value_error(&e.field, e.reason))?;
        let spec_json = serde_json::to_string(&setup.spec)
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        let base = setup.spec.training.base;
        let seed = setup.spec.training.seed;
        let built = py.detach(
            move || -> Result<(Stepper, TangentReference), (String, String)> {
                let config_error = |e: printing::PrintingError| match e {
                    printing::PrintingError::InvalidConfig { field, reason } => (field, reason),
                    other => ("spec".to_string(), other.to_string()),
                };
                let mut env = PrintingEnv::new(setup.env.clone()).map_err(config_error)?;
                let reference = TangentReference::new(&env).with_lag_turn(setup.residual.lag_turn);
                if !setup.residual_action {
                    return Ok((Stepper::Absolute(Box::new(env)), reference));
                }
                let plan = match base {
                    jobs::Base::FollowTangent => Plan::default(),
                    jobs::Base::Refine => {
                        let mut refine = Refine::new(setup.refine.clone(), seed);
                        while refine.step(&mut env, &reference).is_some() {}
                        refine.best_plan().clone()
                    }
                };
                let residual = ResidualEnv::new(env, setup.residual.clone(), plan, seed)
                    .map_err(config_error)?;
                Ok((Stepper::Residual(Box::new(residual)), reference))
            },
        );
        let (stepper, reference) = built.map_err(|(field, reason)| value_error(&field, reason))?;
        let dof = stepper
            .printing()
            .config()
            .dof
            .iter()
            .map(|d| match d {
                printing::Dof::Vx => "vx",
                printing::Dof::Vy => "vy",
                printing::Dof::Vz => "vz",
                printing::Dof::Vphi => "vphi",
                printing::Dof::Vtheta => "vtheta",
            })
            .collect();
        Ok(Task {
            stepper,
            reference,
            follow_speed_m_s: setup.follow_speed_m_s,
            spec_json,
            dof,
        })
    }

    /// The normalised job spec, JSON.
    #[getter]
    fn spec_json(&self) -> String {
        self.spec_json.clone()
    }

    /// Whether the action is a residual on the base plan (else the nozzle velocities).
    #[getter]
    fn residual(&self) -> bool {
        matches!(self.stepper, Stepper::Residual(_))
    }

    /// The nozzle's degrees of freedom, in the order of an absolute action.
    #[getter]
    fn dof(&self) -> Vec<&'static str> {
        self.dof.clone()
    }

    /// Observation length.
    #[getter]
    fn obs_dim(&self) -> usize {
        match &self.stepper {
            Stepper::Absolute(env) => env.obs_dim(),
            Stepper::Residual(env) => env.obs_dim(),
        }
    }

    /// (low, high) of each action component.
    #[getter]
    fn action_bounds(&self) -> Vec<(f64, f64)> {
        match &self.stepper {
            Stepper::Absolute(env) => env.action_bounds(),
            Stepper::Residual(env) => env.action_bounds(),
        }
    }

    /// Control period of the nozzle's servo, s (a residual decision spans several).
    #[getter]
    fn control_period_s(&self) -> f64 {
        self.stepper.printing().config().control_period_s
    }

    /// Starts an episode from the stabilised state; the first observation. On the residual
    /// task `window` (an episode number) starts a two-second training window from a state of
    /// the base's print, as V-RACER's training episodes do; without it the episode is the
    /// whole print.
    #[pyo3(signature = (window=None))]
    fn reset(&mut self, py: Python<'_>, window: Option<u64>) -> PyResult<Vec<f64>> {
        if let Stepper::Residual(env) = &mut self.stepper {
            match window {
                Some(episode) => env.begin_training_episode(episode),
                None => env.begin_evaluation(),
            }
        } else if window.is_some() {
            return Err(value_error(
                "window",
                "training windows exist on the residual task only",
            ));
        }
        let stepper = &mut self.stepper;
        py.detach(|| stepper.environment().reset())
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))
    }

    /// One step: (observation, reward, terminated, truncated). `terminated` is a terminal
    /// state (the nozzle left its height range, or the simulator failed); `truncated` the end
    /// of the target or of the time allowed.
    fn step(&mut self, py: Python<'_>, action: Vec<f64>) -> PyResult<(Vec<f64>, f64, bool, bool)> {
        let (obs, reward, terminated, truncated, _) = self.step_info(py, action)?;
        Ok((obs, reward, terminated, truncated))
    }

    /// [`Task::step`] plus what the Gymnasium wrapper reports every step, in one call:
    /// (observation, reward, terminated, truncated, (printed_length_m, latest_printed,
    /// episode_time_s)).
    #[allow(clippy::type_complexity)]
    fn step_info(
        &mut self,
        py: Python<'_>,
        action: Vec<f64>,
    ) -> PyResult<(Vec<f64>, f64, bool, bool, (f64, Option<[f64; 2]>, f64))> {
        let expected = self.action_bounds().len();
        if action.len() != expected {
            return Err(value_error(
                "action",
                format!("{} values for {expected} action components", action.len()),
            ));
        }
        if action.iter().any(|a| !a.is_finite()) {
            return Err(value_error("action", "every component must be finite"));
        }
        let stepper = &mut self.stepper;
        let step = py
            .detach(|| stepper.environment().step(&action))
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        let env = self.stepper.printing();
        Ok((
            step.obs,
            step.reward,
            step.end == Some(EpisodeEnd::Terminal),
            step.end == Some(EpisodeEnd::Truncated),
            (
                env.printed_length_m(),
                env.printed().last().copied(),
                env.episode_time_s(),
            ),
        ))
    }

    /// Control steps taken in this episode.
    #[getter]
    fn steps(&self) -> usize {
        self.stepper.printing().steps()
    }

    /// Arc length printed in this episode, m.
    #[getter]
    fn printed_length_m(&self) -> f64 {
        self.stepper.printing().printed_length_m()
    }

    /// Simulated time of this episode, s.
    #[getter]
    fn episode_time_s(&self) -> f64 {
        self.stepper.printing().episode_time_s()
    }

    /// The newest point of this episode's printed curve (where the thread last landed), m.
    fn latest_printed(&self) -> Option<[f64; 2]> {
        self.stepper.printing().printed().last().copied()
    }

    /// The target as placed (it starts at the stabilised contact, leaving along +x), m.
    fn target(&self) -> Vec<[f64; 2]> {
        self.stepper.printing().target().points_m.clone()
    }

    /// The printed curve of this episode (the contact's deposit), m.
    fn printed(&self) -> Vec<[f64; 2]> {
        self.stepper.printing().printed().to_vec()
    }

    /// Thread deposited in this episode: [x_m, y_m, t_s, radius_m] per vertex.
    fn deposited(&self) -> Vec<[f64; 4]> {
        self.stepper.printing().deposited_since_snapshot()
    }

    /// The stabilisation's measurements (laying speed, lead-in speed, lag, ...), JSON.
    fn lead_in_json(&self) -> PyResult<String> {
        serde_json::to_string(self.stepper.printing().lead_in())
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))
    }

    /// The metrics of this episode's print against the target, JSON (`null` = infinity).
    fn metrics_json(&self) -> PyResult<String> {
        let metrics = self
            .stepper
            .printing()
            .metrics()
            .map_err(|e| value_error("printed", e))?;
        serde_json::to_string(&metrics).map_err(|e| PyRuntimeError::new_err(e.to_string()))
    }

    /// This episode's print, kept for scoring later ([`FinishedPrint::metrics_json`]): the
    /// metrics cost milliseconds, so the Gymnasium wrapper computes them only when asked.
    fn finished_print(&self) -> FinishedPrint {
        let env = self.stepper.printing();
        FinishedPrint {
            target: env.target().clone(),
            printed: env.printed_polyline(),
            options: env.metric_options(),
        }
    }

    /// The velocities (in `dof` order) a baseline commands for the next step: the baseline as
    /// a policy on the absolute task. `name`: follow, follow-lagged or follow-tangent.
    fn baseline_action(&self, name: &str) -> PyResult<Vec<f64>> {
        let Stepper::Absolute(env) = &self.stepper else {
            return Err(value_error(
                "name",
                "baselines act on the absolute task; on the residual task the zero action is the base",
            ));
        };
        let baseline = baseline_named(name)?;
        let v = baselines::velocity(
            env.as_ref(),
            baseline,
            self.follow_speed_m_s,
            &self.reference,
        );
        Ok(env.config().dof.iter().map(|d| v[d.index()]).collect())
    }

    /// Runs a baseline's whole episode in Rust (as a job does) and returns its return; the
    /// task is then at that episode's end.
    fn run_baseline(&mut self, py: Python<'_>, name: &str) -> PyResult<f64> {
        let baseline = baseline_named(name)?;
        let follow_speed = self.follow_speed_m_s;
        let Stepper::Absolute(env) = &mut self.stepper else {
            return Err(value_error("name", "baselines run on the absolute task"));
        };
        Ok(py.detach(|| baselines::run(env.as_mut(), baseline, follow_speed)))
    }

    /// Runs `steps` steps of a constant action in Rust, resetting at each episode's end, and
    /// returns the sum of rewards: the environment's own speed, with no Python per step.
    fn run_constant(&mut self, py: Python<'_>, action: Vec<f64>, steps: usize) -> PyResult<f64> {
        let stepper = &mut self.stepper;
        py.detach(|| -> Result<f64, String> {
            let env = stepper.environment();
            env.reset().map_err(|e| e.to_string())?;
            let mut total = 0.0;
            for _ in 0..steps {
                let step = env.step(&action).map_err(|e| e.to_string())?;
                total += step.reward;
                if step.end.is_some() {
                    env.reset().map_err(|e| e.to_string())?;
                }
            }
            Ok(total)
        })
        .map_err(PyRuntimeError::new_err)
    }

    /// An independent copy in the same state (shares nothing; no re-stabilisation).
    fn copy(&self) -> Self {
        self.clone()
    }
}

/// One episode's print and target, scored on demand.
#[pyclass(module = "ropetrick._ropetrick", frozen)]
struct FinishedPrint {
    target: Polyline,
    printed: Polyline,
    options: MetricOptions,
}

#[pymethods]
impl FinishedPrint {
    /// The metrics of the print against the target, JSON (`null` = infinity), as
    /// `Task.metrics_json` gives them at the episode's end.
    fn metrics_json(&self, py: Python<'_>) -> PyResult<String> {
        let metrics = py
            .detach(|| pattern::metrics::evaluate(&self.target, &self.printed, &self.options))
            .map_err(|e| value_error("printed", e))?;
        serde_json::to_string(&metrics).map_err(|e| PyRuntimeError::new_err(e.to_string()))
    }
}

fn baseline_named(name: &str) -> PyResult<Baseline> {
    Baseline::ALL
        .into_iter()
        .find(|b| b.name() == name)
        .ok_or_else(|| {
            value_error(
                "name",
                format!("unknown baseline `{name}`: follow, follow-lagged or follow-tangent"),
            )
        })
}

/// Runs the simulator on a CONFIG (JSON, as `ropetrick simulate --config`) and returns RESULT
/// (JSON). Errors name the CONFIG field.
#[pyfunction]
fn simulate(py: Python<'_>, config_json: &str) -> PyResult<String> {
    let deserializer = &mut serde_json::Deserializer::from_str(config_json);
    let config: viscous_thread::config::SimConfig = serde_path_to_error::deserialize(deserializer)
        .map_err(|e| value_error(&e.path().to_string(), e.inner()))?;
    config.validate().map_err(|e| value_error("config", e))?;
    let result = py
        .detach(|| viscous_thread::config::run(&config, &mut |_| {}))
        .map_err(|e| PyRuntimeError::new_err(format!("simulation failed: {e}")))?;
    serde_json::to_string(&result).map_err(|e| PyRuntimeError::new_err(e.to_string()))
}

/// Reads a target file's bytes (SVG, CSV, points JSON; `file_name` tells the kind) and returns
/// the normalised target (JSON, as `ropetrick target` writes it).
#[pyfunction]
#[pyo3(signature = (data, file_name, fit_width_m=None))]
fn load_target(data: &[u8], file_name: &str, fit_width_m: Option<f64>) -> PyResult<String> {
    let normalisation = Normalisation {
        fit_width_m,
        ..Normalisation::default()
    };
    let target = pattern::target_from_file_bytes(data, file_name, &normalisation)
        .map_err(|e| value_error("target", e))?;
    serde_json::to_string(&target).map_err(|e| PyRuntimeError::new_err(e.to_string()))
}

/// The metrics of `printed` against `target` (lists of [x_m, y_m]), JSON; `options_json` is a
/// metrics options object (`{}` for the defaults).
#[pyfunction]
#[pyo3(signature = (target, printed, options_json="{}"))]
fn metrics(target: Vec<[f64; 2]>, printed: Vec<[f64; 2]>, options_json: &str) -> PyResult<String> {
    let target = Polyline::new(target).map_err(|e| value_error("target", e))?;
    let printed = Polyline::new(printed).map_err(|e| value_error("printed", e))?;
    let options: MetricOptions =
        serde_json::from_str(options_json).map_err(|e| value_error("options", e))?;
    let metrics = pattern::metrics::evaluate(&target, &printed, &options)
        .map_err(|e| value_error("metrics", e))?;
    serde_json::to_string(&metrics).map_err(|e| PyRuntimeError::new_err(e.to_string()))
}

#[pymodule]
fn _ropetrick(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Task>()?;
    m.add_class::<FinishedPrint>()?;
    m.add_function(wrap_pyfunction!(simulate, m)?)?;
    m.add_function(wrap_pyfunction!(load_target, m)?)?;
    m.add_function(wrap_pyfunction!(metrics, m)?)?;
    Ok(())
}
