//! The printing environment (seed paper §3–4): the nozzle's velocities on the job's degrees of
//! freedom are the actions, the viscous-thread simulator lays the thread, and the reward is minus
//! the deviation between target and print integrated over the arc length printed in the step.
//!
//! Stabilisation (once per job, [`LeadIn`]): unless v0 is given, the nozzle first holds still
//! until the thread has coiled for 3 s and the laying speed U_c is measured as the rate of
//! deposited arc length over the last second; then it moves at v0 = 1.2·U_c (the straight trace
//! needs V ≥ 1.05 U_c, physics.md §2) along +x until the trace is straight: every point laid in
//! the last second lies further along +x than the one before and their RMS distance from their
//! least-squares line is below half the deposited thread radius. That state is the snapshot each
//! episode restarts from. The target is rotated so it leaves tangent to +x and moved to start at
//! the contact point of the snapshot; the printed curve starts there too, so S = 0 for both.

use crate::PrintingError;
use crate::env::EpisodeEnd;
use crate::env::{Environment, Step};
use pattern::Polyline;
use serde::{Deserialize, Serialize};
use viscous_thread::{NozzlePose, NozzleVelocity, SimParams, Simulation};

/// A nozzle degree of freedom the policy controls.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Dof {
    /// Velocity along x, m/s.
    Vx,
    /// Velocity along y, m/s.
    Vy,
    /// Vertical velocity, m/s.
    Vz,
    /// Azimuth rate of the extrusion direction, rad/s.
    Vphi,
    /// Tilt rate of the extrusion direction, rad/s.
    Vtheta,
}

impl Dof {
    /// Index in [`NozzleVelocity`].
    pub fn index(self) -> usize {
        match self {
            Dof::Vx => 0,
            Dof::Vy => 1,
            Dof::Vz => 2,
            Dof::Vphi => 3,
            Dof::Vtheta => 4,
        }
    }

    fn is_linear(self) -> bool {
        matches!(self, Dof::Vx | Dof::Vy | Dof::Vz)
    }
}

/// What the policy observes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Observation {
    /// The paper's state: printed arc length S, the nozzle pose on the active DOFs, the last
    /// action (dimension 1 + 2·DOFs: 3 to 11).
    Paper,
    /// Beyond the paper: the paper's state plus the next `lookahead_points` target points ahead
    /// of S relative to the contact point, the contact point (relative to the start), and the
    /// nozzle-to-contact lag.
    Rich,
    /// The residual task's target-aware observation in the frame of the deposited trace at the
    /// contact point (`residual` module); only with the residual action.
    Contact,
}

/// The printing environment's configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EnvConfig {
    /// Fluid, nozzle and numerics of the simulator.
    pub sim: SimParams,
    /// The target curve (any placement: it is moved to the contact point of the lead-in).
    pub target: Polyline,
    /// Initial nozzle height, m.
    pub height_m: f64,
    /// Lowest valid height, m.
    pub min_height_m: f64,
    /// Highest valid height, m.
    pub max_height_m: f64,
    /// Controlled degrees of freedom (non-empty, no repeats).
    pub dof: Vec<Dof>,
    /// Bound on each linear velocity component, m/s.
    pub max_speed_m_s: f64,
    /// Bound on each angular rate, rad/s.
    pub max_angular_speed_rad_s: f64,
    /// Control (actuation) period, s. The paper: 0.01.
    pub control_period_s: f64,
    /// Lead-in speed v0, m/s; `None` = 1.2 × the measured laying speed.
    pub lead_in_speed_m_s: Option<f64>,
    /// Observation kind.
    pub observation: Observation,
    /// Step limit per episode (truncation).
    pub max_steps: usize,
    /// Reward on an invalid height (≤ 0); `None` = −L² (L the target length), far below any
    /// deviation integral a print of that length can reach while it stays within L of the target.
    #[serde(default)]
    pub invalid_height_reward: Option<f64>,
    /// Target points in the rich observation.
    #[serde(default = "default_lookahead_points")]
    pub lookahead_points: usize,
    /// Their spacing along the target, m.
    #[serde(default = "default_lookahead_spacing")]
    pub lookahead_spacing_m: f64,
    /// Longest lead-in (and still phase) before giving up, s.
    #[serde(default = "default_max_lead_in")]
    pub max_lead_in_s: f64,
}

fn default_lookahead_points() -> usize {
    4
}
fn default_lookahead_spacing() -> f64 {
    2e-3
}
fn default_max_lead_in() -> f64 {
    20.0
}

impl EnvConfig {
    /// The paper's straight-line set-up (Fig. 2A): default fluid, h = 7 cm, vx and vy bounded by
    /// `max_speed_m_s`, a line of `length_m`.
    pub fn straight_line(length_m: f64, max_speed_m_s: f64) -> Result<Self, PrintingError> {
        let target = Polyline::new(vec![[0.0, 0.0], [length_m, 0.0]]).map_err(|e| {
            PrintingError::Pattern {
                during: "target".into(),
                message: e.to_string(),
            }
        })?;
        Ok(EnvConfig {
            sim: SimParams::ribe_2006(),
            target,
            height_m: 0.07,
            min_height_m: 0.02,
            max_height_m: 0.10,
            dof: vec![Dof::Vx, Dof::Vy],
            max_speed_m_s,
            max_angular_speed_rad_s: 1.0,
            control_period_s: 0.01,
            lead_in_speed_m_s: None,
            observation: Observation::Paper,
            max_steps: 2000,
            invalid_height_reward: None,
            lookahead_points: default_lookahead_points(),
            lookahead_spacing_m: default_lookahead_spacing(),
            max_lead_in_s: default_max_lead_in(),
        })
    }

    /// Check every range; the error names the field (prefixed `env.`).
    pub fn validate(&self) -> Result<(), PrintingError> {
        self.sim
            .validate()
            .map_err(|e| PrintingError::config("env.sim", e.to_string()))?;
        let pos = |field: &str, v: f64| -> Result<(), PrintingError> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(PrintingError::config(
                    field,
                    format!("must be finite and > 0, got {v}"),
                ))
            }
        };
        pos("env.height_m", self.height_m)?;
        pos("env.min_height_m", self.min_height_m)?;
        pos("env.max_height_m", self.max_height_m)?;
        if !(self.min_height_m <= self.height_m && self.height_m <= self.max_height_m) {
            return Err(PrintingError::config(
                "env.height_m",
                format!(
                    "must lie in [min_height_m, max_height_m] = [{}, {}]",
                    self.min_height_m, self.max_height_m
                ),
            ));
        }
        pos("env.max_speed_m_s", self.max_speed_m_s)?;
        pos("env.max_angular_speed_rad_s", self.max_angular_speed_rad_s)?;
        pos("env.control_period_s", self.control_period_s)?;
        if let Some(v0) = self.lead_in_speed_m_s {
            pos("env.lead_in_speed_m_s", v0)?;
        }
        pos("env.max_lead_in_s", self.max_lead_in_s)?;
        pos("env.lookahead_spacing_m", self.lookahead_spacing_m)?;
        if self.dof.is_empty() {
            return Err(PrintingError::config(
                "env.dof",
                "needs at least one degree of freedom",
            ));
        }
        for (i, d) in self.dof.iter().enumerate() {
            if self.dof[..i].contains(d) {
                return Err(PrintingError::config(
                    "env.dof",
                    format!("{d:?} appears twice"),
                ));
            }
        }
        if self.max_steps == 0 {
            return Err(PrintingError::config("env.max_steps", "must be >= 1"));
        }
        if self.target.length_m().is_nan() || self.target.length_m() <= 0.0 {
            return Err(PrintingError::config(
                "env.target",
                "target has zero length",
            ));
        }
        if let Some(r) = self.invalid_height_reward
            && !(r.is_finite() && r <= 0.0)
        {
            return Err(PrintingError::config(
                "env.invalid_height_reward",
                "must be finite and <= 0",
            ));
        }
        Ok(())
    }
}

/// The measured stabilisation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LeadIn {
    /// Laying speed measured with the nozzle held still (or v0 when v0 was given), m/s.
    pub laying_speed_m_s: f64,
    /// Lead-in speed v0, m/s.
    pub lead_in_speed_m_s: f64,
    /// Nozzle minus contact point at the snapshot (the steady lag), m.
    pub lag_m: [f64; 2],
    /// Simulated time at the snapshot, s.
    pub snapshot_time_s: f64,
    /// Whether the straightness criterion was met (false: the lead-in hit `max_lead_in_s`).
    pub straight: bool,
    /// RMS spread of the last second of trace at the snapshot, m.
    pub spread_m: f64,
    /// Simulated time at which the nozzle, held still until the coil was steady, started the
    /// lead-in along +x, s (0 in checkpoints written before it was recorded).
    #[serde(default)]
    pub motion_start_s: f64,
    /// Nozzle position (x, y, z) while it was held still, m.
    #[serde(default)]
    pub still_nozzle_m: [f64; 3],
}

fn sim_err(during: &str) -> impl Fn(viscous_thread::SimError) -> PrintingError + '_ {
    move |e| PrintingError::Simulation {
        during: during.to_string(),
        message: e.to_string(),
    }
}

fn arc_length(points: &[[f64; 2]]) -> f64 {
    points
        .windows(2)
        .map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1]))
        .sum()
}

/// Run the stabilisation: returns the snapshot and its measurements.
pub fn stabilise(cfg: &EnvConfig) -> Result<(Simulation, LeadIn), PrintingError> {
    let pose = NozzlePose::at_height(cfg.height_m);
    let mut sim = Simulation::new(cfg.sim, pose).map_err(sim_err("stabilisation"))?;
    let period = cfg.control_period_s.max(0.01);
    let measured_laying = match cfg.lead_in_speed_m_s {
        Some(_) => None,
        None => {
            // Hold still until the thread has touched the plate for 3 s, then measure.
            let mut contact_since: Option<f64> = None;
            loop {
                sim.advance([0.0; 5], period)
                    .map_err(sim_err("stabilisation (still phase)"))?;
                if contact_since.is_none() && sim.deposited_len() > 0 {
                    contact_since = Some(sim.time_s());
                }
                if let Some(t0) = contact_since
                    && sim.time_s() - t0 >= 3.0
                {
                    break;
                }
                if sim.time_s() > cfg.max_lead_in_s {
                    return Err(PrintingError::Simulation {
                        during: "stabilisation (still phase)".into(),
                        message: format!(
                            "thread did not coil for 3 s within {} s",
                            cfg.max_lead_in_s
                        ),
                    });
                }
            }
            let t_now = sim.time_s();
            let pts: Vec<[f64; 2]> = sim
                .deposited()
                .iter()
                .filter(|p| p.t_s >= t_now - 1.0)
                .map(|p| [p.x_m, p.y_m])
                .collect();
            let rate = arc_length(&pts) / 1.0;
            if rate.is_nan() || rate <= 0.0 {
                return Err(PrintingError::Simulation {
                    during: "stabilisation (still phase)".into(),
                    message: "no deposition in the last second".into(),
                });
            }
            Some(rate)
        }
    };
    let v0 = cfg
        .lead_in_speed_m_s
        .unwrap_or_else(|| 1.2 * measured_laying.unwrap_or(0.0));
    let laying = measured_laying.unwrap_or(v0);
    let start = sim.time_s();
    let still = sim.nozzle();
    let window = 1.0;
    let (straight, spread) = loop {
        sim.advance([v0, 0.0, 0.0, 0.0, 0.0], period)
            .map_err(sim_err("stabilisation (lead-in)"))?;
        let t = sim.time_s();
        if t - start >= window + 0.5 {
            let recent: Vec<_> = sim
                .deposited()
                .into_iter()
                .filter(|p| p.t_s >= t - window)
                .collect();
            let advancing = recent.windows(2).all(|w| w[1].x_m > w[0].x_m);
            let spread = viscous_thread::analysis::trace_spread_m(&recent, t - window)
                .unwrap_or(f64::INFINITY);
            let radius =
                recent.iter().map(|p| p.radius_m).sum::<f64>() / recent.len().max(1) as f64;
            if recent.len() >= 3 && advancing && spread < 0.5 * radius {
                break (true, spread);
            }
            if t - start > cfg.max_lead_in_s {
                break (false, spread);
            }
        }
    };
    let contact = sim.contact().ok_or_else(|| PrintingError::Simulation {
        during: "stabilisation".into(),
        message: "no contact point after the lead-in".into(),
    })?;
    let nozzle = sim.nozzle();
    let lead = LeadIn {
        laying_speed_m_s: laying,
        lead_in_speed_m_s: v0,
        lag_m: [nozzle.x_m - contact.x_m, nozzle.y_m - contact.y_m],
        snapshot_time_s: sim.time_s(),
        straight,
        spread_m: spread,
        motion_start_s: start,
        still_nozzle_m: [still.x_m, still.y_m, still.z_m],
    };
    Ok((sim, lead))
}

/// The direction `target` leaves its start in, rad from +x: [`place_target`] turns the target
/// by minus this, so a point of the simulator's frame turned by it is back in the frame the
/// target was given in (the G-code and pattern.svg are drawn so).
pub fn start_heading_rad(target: &Polyline) -> f64 {
    let tangent = target.tangent_at_m(0.0);
    tangent[1].atan2(tangent[0])
}

/// The target rotated to leave tangent to +x and moved to start at `start`.
pub fn place_target(target: &Polyline, start: [f64; 2]) -> Polyline {
    let origin = target.point_at_m(0.0);
    target
        .translated([-origin[0], -origin[1]])
        .rotated(-start_heading_rad(target))
        .translated(start)
}

/// Where a point of the placed frame (the simulator's, where the target starts at `start`)
/// lies in the frame the `target` was given in: the inverse of [`place_target`]. The job page
/// draws live deposits over the target as the user gave it.
pub fn unplace_point(target: &Polyline, start: [f64; 2], p: [f64; 2]) -> [f64; 2] {
    let (s, c) = start_heading_rad(target).sin_cos();
    let origin = target.point_at_m(0.0);
    let (dx, dy) = (p[0] - start[0], p[1] - start[1]);
    [origin[0] + c * dx - s * dy, origin[1] + s * dx + c * dy]
}

/// A recorded run (for the result).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Recording {
    /// [t, x, y, z, φ, θ] of the nozzle after each control period (first row: the snapshot).
    pub nozzle: Vec<[f64; 6]>,
}

/// The state of an episode in progress, to restart a later episode from it (training windows
/// that start part-way through a print).
#[derive(Debug, Clone)]
pub struct EpisodeState {
    sim: Simulation,
    printed: Vec<[f64; 2]>,
    printed_length_m: f64,
    seen_deposited: usize,
    last_action: Vec<f64>,
    steps: usize,
}

/// The printing environment: restarts from the snapshot every episode.
#[derive(Clone)]
pub struct PrintingEnv {
    cfg: EnvConfig,
    snapshot: Simulation,
    lead_in: LeadIn,
    target: Polyline,
    target_length_m: f64,
    start_pose: NozzlePose,
    snapshot_deposited: usize,
    /// The episode in progress.
    ep: EpisodeState,
    sim_failure: Option<String>,
    recording: Option<Recording>,
}

impl PrintingEnv {
    /// Validate, stabilise and place the target.
    pub fn new(cfg: EnvConfig) -> Result<Self, PrintingError> {
        cfg.validate()?;
        let (snapshot, lead_in) = stabilise(&cfg)?;
        let contact = snapshot.contact().expect("checked in stabilise");
        let target = place_target(&cfg.target, [contact.x_m, contact.y_m]);
        let target_length_m = target.length_m();
        let start_pose = snapshot.nozzle();
        let snapshot_deposited = snapshot.deposited_len();
        let sim = snapshot.clone();
        let n_dof = cfg.dof.len();
        let mut env = PrintingEnv {
            cfg,
            snapshot,
            lead_in,
            target,
            target_length_m,
            start_pose,
            snapshot_deposited,
            ep: EpisodeState {
                sim,
                printed: Vec::new(),
                printed_length_m: 0.0,
                seen_deposited: 0,
                last_action: vec![0.0; n_dof],
                steps: 0,
            },
            sim_failure: None,
            recording: None,
        };
        env.restart();
        Ok(env)
    }

    /// The same stabilised thread with another target: the snapshot is reused, so this costs
    /// no simulation (`cfg.target` and `max_steps` change; the height, fluid and nozzle stay).
    pub fn with_target(&self, target: Polyline, max_steps: usize) -> PrintingEnv {
        let contact = self.snapshot.contact().expect("checked in stabilise");
        let mut cfg = self.cfg.clone();
        cfg.target = target;
        cfg.max_steps = max_steps.max(1);
        let placed = place_target(&cfg.target, [contact.x_m, contact.y_m]);
        let mut env = PrintingEnv {
            target_length_m: placed.length_m(),
            target: placed,
            cfg,
            snapshot: self.snapshot.clone(),
            lead_in: self.lead_in,
            start_pose: self.start_pose,
            snapshot_deposited: self.snapshot_deposited,
            ep: self.ep.clone(),
            sim_failure: None,
            recording: None,
        };
        env.restart();
        env
    }

    /// The steady coil the still nozzle laid before the lead-in (`None` when the stabilisation
    /// was given a lead-in speed, so had no still phase).
    pub fn still_coil(&self) -> Option<viscous_thread::analysis::CoilMeasurement> {
        let start = self.lead_in.motion_start_s;
        let still: Vec<_> = self
            .snapshot
            .deposited()
            .into_iter()
            .filter(|p| p.t_s < start)
            .collect();
        viscous_thread::analysis::measure_coil(&still, start - 1.5)
    }

    fn restart(&mut self) {
        self.ep.sim = self.snapshot.clone();
        let contact = self.ep.sim.contact().expect("snapshot has a contact");
        self.ep.printed = vec![[contact.x_m, contact.y_m]];
        self.ep.seen_deposited = self.snapshot_deposited;
        self.ep.printed_length_m = 0.0;
        self.ep.last_action = vec![0.0; self.cfg.dof.len()];
        self.ep.steps = 0;
        self.sim_failure = None;
        if let Some(rec) = &mut self.recording {
            *rec = Recording::default();
            rec.nozzle
                .push(pose_row(self.ep.sim.time_s(), self.ep.sim.nozzle()));
        }
    }

    /// The configuration.
    pub fn config(&self) -> &EnvConfig {
        &self.cfg
    }

    /// The episode so far, to [`restore`](Self::restore) later.
    pub fn episode_state(&self) -> EpisodeState {
        self.ep.clone()
    }

    /// Continue from a saved episode state (recording, if on, restarts empty there).
    pub fn restore(&mut self, state: &EpisodeState) {
        self.ep = state.clone();
        self.sim_failure = None;
        if let Some(rec) = &mut self.recording {
            *rec = Recording::default();
            rec.nozzle
                .push(pose_row(self.ep.sim.time_s(), self.ep.sim.nozzle()));
        }
    }

    /// Control steps taken in this episode.
    pub fn steps(&self) -> usize {
        self.ep.steps
    }

    /// Length of the placed target, m.
    pub fn target_length_m(&self) -> f64 {
        self.target_length_m
    }

    /// The printed curve of this episode as a polyline (a single point is doubled).
    pub fn printed_polyline(&self) -> Polyline {
        let mut pts = self.ep.printed.clone();
        if pts.len() < 2 {
            pts.push(pts[0]);
        }
        Polyline::new(pts).expect("deposited points are finite")
    }

    /// The pattern metrics of this episode's print against the placed target, with the print
    /// time and height filled in (an error when the print cannot be scored, e.g. nothing was
    /// printed).
    pub fn metrics(&self) -> Result<pattern::metrics::Metrics, pattern::PatternError> {
        pattern::metrics::evaluate(
            &self.target,
            &self.printed_polyline(),
            &self.metric_options(),
        )
    }

    /// The options [`metrics`](Self::metrics) scores this episode with: the nozzle height and
    /// the episode's print time (for v*), the rest the defaults.
    pub fn metric_options(&self) -> pattern::metrics::MetricOptions {
        let print_time_s = self.episode_time_s();
        pattern::metrics::MetricOptions {
            height_m: Some(self.cfg.height_m),
            print_time_s: (print_time_s > 0.0).then_some(print_time_s),
            ..pattern::metrics::MetricOptions::default()
        }
    }

    /// [`metrics`](Self::metrics) and the composite shape score they give, m (+∞ when the print
    /// cannot be scored or the simulation failed).
    pub fn scored(
        &self,
    ) -> (
        Result<pattern::metrics::Metrics, pattern::PatternError>,
        f64,
    ) {
        let metrics = self.metrics();
        let score = match &metrics {
            Ok(m) if self.sim_failure.is_none() => m.composite_score_m,
            _ => f64::INFINITY,
        };
        (metrics, score)
    }

    /// The composite shape score of this episode's print, m (see [`scored`](Self::scored)).
    pub fn composite_score_m(&self) -> f64 {
        self.scored().1
    }

    /// The measured stabilisation.
    pub fn lead_in(&self) -> &LeadIn {
        &self.lead_in
    }

    /// The target as placed.
    pub fn target(&self) -> &Polyline {
        &self.target
    }

    /// The nozzle pose at the snapshot.
    pub fn start_pose(&self) -> NozzlePose {
        self.start_pose
    }

    /// Printed arc length so far in this episode, m.
    pub fn printed_length_m(&self) -> f64 {
        self.ep.printed_length_m
    }

    /// The printed curve so far (from the snapshot's contact point).
    pub fn printed(&self) -> &[[f64; 2]] {
        &self.ep.printed
    }

    /// Deposited points of this episode, [x, y, t, radius].
    pub fn deposited_since_snapshot(&self) -> Vec<[f64; 4]> {
        self.ep
            .sim
            .deposited_from(self.snapshot_deposited.saturating_sub(1))
            .iter()
            .map(|p| [p.x_m, p.y_m, p.t_s, p.radius_m])
            .collect()
    }

    /// Simulated time since the snapshot, s.
    pub fn episode_time_s(&self) -> f64 {
        self.ep.sim.time_s() - self.lead_in.snapshot_time_s
    }

    /// The simulator's message if the episode ended on a simulation failure.
    pub fn sim_failure(&self) -> Option<&str> {
        self.sim_failure.as_deref()
    }

    /// Start recording the nozzle path (cleared at every reset).
    pub fn set_recording(&mut self, on: bool) {
        self.recording = on.then(Recording::default);
    }

    /// The recording of the current episode.
    pub fn recording(&self) -> Option<&Recording> {
        self.recording.as_ref()
    }

    /// The simulator now.
    pub fn simulation(&self) -> &Simulation {
        &self.ep.sim
    }

    fn invalid_height_reward(&self) -> f64 {
        self.cfg
            .invalid_height_reward
            .unwrap_or(-self.target_length_m * self.target_length_m)
    }

    /// Bounds of each controlled DOF.
    pub fn bounds(&self) -> Vec<(f64, f64)> {
        self.cfg
            .dof
            .iter()
            .map(|d| {
                let b = if d.is_linear() {
                    self.cfg.max_speed_m_s
                } else {
                    self.cfg.max_angular_speed_rad_s
                };
                (-b, b)
            })
            .collect()
    }

    /// The observation now (the `paper` or `rich` layout; `contact` is the residual task's and
    /// reads as `paper` here).
    pub fn observation(&self) -> Vec<f64> {
        let pose = self.ep.sim.nozzle();
        let mut obs = vec![self.ep.printed_length_m];
        for d in &self.cfg.dof {
            obs.push(match d {
                Dof::Vx => pose.x_m - self.start_pose.x_m,
                Dof::Vy => pose.y_m - self.start_pose.y_m,
                Dof::Vz => pose.z_m,
                Dof::Vphi => pose.phi_rad,
                Dof::Vtheta => pose.theta_rad,
            });
        }
        obs.extend_from_slice(&self.ep.last_action);
        if self.cfg.observation == Observation::Rich {
            let contact = *self.ep.printed.last().expect("printed has its start");
            let contact = match self.ep.sim.contact() {
                Some(c) => [c.x_m, c.y_m],
                None => contact,
            };
            for k in 1..=self.cfg.lookahead_points {
                let p = self
                    .target
                    .point_at_m(self.ep.printed_length_m + k as f64 * self.cfg.lookahead_spacing_m);
                obs.push(p[0] - contact[0]);
                obs.push(p[1] - contact[1]);
            }
            obs.push(contact[0] - self.start_pose.x_m);
            obs.push(contact[1] - self.start_pose.y_m);
            obs.push(pose.x_m - contact[0]);
            obs.push(pose.y_m - contact[1]);
        }
        obs
    }

    /// Observation dimension.
    pub fn observation_dim(&self) -> usize {
        let base = 1 + 2 * self.cfg.dof.len();
        match self.cfg.observation {
            Observation::Paper | Observation::Contact => base,
            Observation::Rich => base + 2 * self.cfg.lookahead_points + 4,
        }
    }

    /// Apply a full nozzle velocity for one control period (used by the baselines and by
    /// [`Environment::step`]).
    pub fn step_velocity(&mut self, velocity: NozzleVelocity) -> Step {
        self.ep.steps += 1;
        let advanced = self.ep.sim.advance(velocity, self.cfg.control_period_s);
        if let Some(rec) = &mut self.recording {
            rec.nozzle
                .push(pose_row(self.ep.sim.time_s(), self.ep.sim.nozzle()));
        }
        if let Err(e) = advanced {
            self.sim_failure = Some(e.to_string());
            return Step {
                obs: self.observation(),
                reward: self.invalid_height_reward(),
                end: Some(EpisodeEnd::Terminal),
            };
        }
        let before = self.ep.printed_length_m;
        let new_points = self.ep.sim.deposited_from(self.ep.seen_deposited);
        self.ep.seen_deposited += new_points.len();
        for p in new_points {
            let last = *self.ep.printed.last().expect("start point");
            self.ep.printed_length_m += (p.x_m - last[0]).hypot(p.y_m - last[1]);
            self.ep.printed.push([p.x_m, p.y_m]);
        }
        let z = self.ep.sim.nozzle().z_m;
        if !(self.cfg.min_height_m..=self.cfg.max_height_m).contains(&z) {
            return Step {
                obs: self.observation(),
                reward: self.invalid_height_reward(),
                end: Some(EpisodeEnd::Terminal),
            };
        }
        let s1 = self.ep.printed_length_m.min(self.target_length_m);
        let reward = if s1 > before && self.ep.printed.len() >= 2 {
            let printed = Polyline::new(self.ep.printed.clone()).expect("finite deposited points");
            -pattern::metrics::deviation_integral(&self.target, &printed, before, s1)
        } else {
            0.0
        };
        let done =
            self.ep.printed_length_m >= self.target_length_m || self.ep.steps >= self.cfg.max_steps;
        Step {
            obs: self.observation(),
            reward,
            end: done.then_some(EpisodeEnd::Truncated),
        }
    }
}

fn pose_row(t: f64, p: NozzlePose) -> [f64; 6] {
    [t, p.x_m, p.y_m, p.z_m, p.phi_rad, p.theta_rad]
}

impl Environment for PrintingEnv {
    fn obs_dim(&self) -> usize {
        self.observation_dim()
    }

    fn action_bounds(&self) -> Vec<(f64, f64)> {
        self.bounds()
    }

    fn reset(&mut self) -> Result<Vec<f64>, PrintingError> {
        self.restart();
        Ok(self.observation())
    }

    fn step(&mut self, action: &[f64]) -> Result<Step, PrintingError> {
        if action.len() != self.cfg.dof.len() {
            return Err(PrintingError::config(
                "env.action",
                format!(
                    "{} values for {} degrees of freedom",
                    action.len(),
                    self.cfg.dof.len()
                ),
            ));
        }
        let bounds = self.bounds();
        let mut velocity = [0.0; 5];
        for ((d, a), (lo, hi)) in self.cfg.dof.iter().zip(action).zip(&bounds) {
            velocity[d.index()] = a.clamp(*lo, *hi);
        }
        self.ep.last_action = action
            .iter()
            .zip(&bounds)
            .map(|(a, (lo, hi))| a.clamp(*lo, *hi))
            .collect();
        Ok(self.step_velocity(velocity))
    }
}

#[cfg(test)]
mod placement_tests {
    use super::{place_target, unplace_point};
    use pattern::Polyline;

    #[test]
    fn unplace_point_inverts_place_target() {
        // A kinked curve leaving at 30° from (0.01, -0.02).
        let (s, c) = 30f64.to_radians().sin_cos();
        let target = Polyline::new(vec![
            [0.01, -0.02],
            [0.01 + 0.005 * c, -0.02 + 0.005 * s],
            [0.02, -0.01],
        ])
        .unwrap();
        let start = [0.0226, 4.6e-7];
        let placed = place_target(&target, start);
        assert!(
            (placed.points_m[1][1] - start[1]).abs() < 1e-15,
            "placed leaves along +x"
        );
        for (given, moved) in target.points_m.iter().zip(&placed.points_m) {
            let back = unplace_point(&target, start, *moved);
            assert!(
                (back[0] - given[0]).abs() < 1e-15 && (back[1] - given[1]).abs() < 1e-15,
                "{back:?} vs {given:?}"
            );
        }
    }
}
