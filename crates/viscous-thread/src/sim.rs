//! The simulation: thread state (a `VecDeque` of vertices from the plate up to the nozzle),
//! one time step, emission at the nozzle, sticking and removal at the plate, adaptive
//! remeshing, automatic time step with halving, snapshot (`Clone`) and the queries.
//!
//! # Model (Discrete Viscous Threads, centreline + spin form)
//! Unknowns per vertex: velocity v_i; per edge: spin s_e (angular velocity about its tangent).
//! The angular velocity of edge e is ω_e = t_e × (v_{e+1} − v_e)/ℓ_e + s_e t_e. Viscous
//! dissipation (Rayleigh function, all rates objective: a rigid motion has equal ω_e and zero
//! stretching, hence no force):
//! - stretching (Trouton): ½ (3μA_e/ℓ_e) (t_e·(v_{e+1} − v_e))²;
//! - bending: ½ (3μI_i/l_i) |P⊥ (ω_i − ω_{i−1})|², twisting ½ (μJ_i/l_i) (t̄_i·(ω_i − ω_{i−1}))²
//!   at each interior vertex (l_i Voronoi length, t̄_i mean tangent, radius the mean of the two
//!   edges').
//!
//! No material or reference frames are stored: viscous stresses depend on rates only, and the
//! rates above need only positions, velocities and spins. The two edges inside the nozzle have
//! their spin prescribed to 0, the spin of a frame parallel-transported with the extrusion
//! direction (its angular velocity d × ḋ has no component along d), so a change of tilt
//! imposes no twist.
//!
//! Every edge keeps its volume, so a_e = sqrt(V_e/(πℓ_e)). Lumped masses ρ(V_{i−1}+V_i)/2,
//! gravity, and surface tension as an axial tension πγ(a + a²a'') per edge (the a²a'' term
//! keeps radius ripples shorter than the radius stable, as on a real thread), explicit by
//! default (`numerics.surface_tension_implicitness` adds its transverse stiffness dt²·K_γ).
//! Vertices stick to the plate when z ≤ 1.05·a (at the interpolated touch-down point); every
//! free vertex already laid over by K newer stuck ones sticks too, and stuck vertices below the
//! last K leave the solve for the deposited curve.
//!
//! # Time step: linearly implicit, chosen by measurement
//! (M + dt·D(xⁿ) + dt²·K_γ) vⁿ⁺¹ = M vⁿ + dt·f(xⁿ), x ⁿ⁺¹ = xⁿ + dt·vⁿ⁺¹, one banded Cholesky
//! per step. A viscous force is linear in the velocities at fixed geometry, so this is
//! backward Euler with the geometry lagged by one step; `numerics.iterations ≥ 2` re-evaluates
//! D at the predicted end-of-step geometry (Picard iterations towards backward Euler).
//! Measured at 5 cm with the default fluid (BENCHMARKS.md): a second linearisation doubles
//! the cost per step and moves frequency, radius and U_c *away* from a small-step reference
//! (−8%, −11%, −19% against +2%, +2%, +4% for the linearly implicit step); 3 iterations give
//! yet another answer and 4 or more diverge (the thread pinches off), i.e. the fixed point does
//! not converge at this step. Backward Euler would need Newton with the geometric Jacobian of
//! D(x)·v; it was not built, because the linearly implicit step is already within 4% of the
//! small-step reference at a fifth of its cost and is stable up to ≈ 1 relative deformation
//! per step (the automatic dt keeps it at 0.1). At these Reynolds numbers the motion is
//! quasi-static, so the step is effectively an explicit update of the geometry with an exact
//! Stokes-like velocity solve, and its accuracy is set by the deformation per step.

use std::collections::VecDeque;
use std::f64::consts::PI;

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::band::BandMatrix;
use crate::jet::JetProfile;
use crate::vec3::{self, V3, add, cross, dot, norm, scale, sub};
use crate::{SimError, SimParams};

/// Pose of the nozzle: exit point and extrusion direction d(φ, θ) = (sinθcosφ, sinθsinφ, −cosθ).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct NozzlePose {
    /// Exit point x in m.
    pub x_m: f64,
    /// Exit point y in m.
    pub y_m: f64,
    /// Exit point height above the plate in m.
    pub z_m: f64,
    /// Azimuth φ of the extrusion direction in rad.
    pub phi_rad: f64,
    /// Polar tilt θ of the extrusion direction from the downward vertical in rad.
    pub theta_rad: f64,
}

impl NozzlePose {
    /// A vertical nozzle at height `z_m` above the origin.
    pub fn at_height(z_m: f64) -> Self {
        Self {
            x_m: 0.0,
            y_m: 0.0,
            z_m,
            phi_rad: 0.0,
            theta_rad: 0.0,
        }
    }

    /// Unit extrusion direction d(φ, θ).
    pub fn direction(&self) -> [f64; 3] {
        let (st, ct) = self.theta_rad.sin_cos();
        let (sp, cp) = self.phi_rad.sin_cos();
        [st * cp, st * sp, -ct]
    }

    fn position(&self) -> V3 {
        [self.x_m, self.y_m, self.z_m]
    }

    fn moved(&self, vel: &NozzleVelocity, dt: f64) -> Self {
        Self {
            x_m: self.x_m + vel[0] * dt,
            y_m: self.y_m + vel[1] * dt,
            z_m: self.z_m + vel[2] * dt,
            phi_rad: self.phi_rad + vel[3] * dt,
            theta_rad: self.theta_rad + vel[4] * dt,
        }
    }
}

/// Nozzle velocity: [vx, vy, vz] in m/s, [vφ, vθ] in rad/s.
pub type NozzleVelocity = [f64; 5];

/// A point of the deposited curve, in the plate's frame (the lab frame at t = 0; on a still
/// plate simply the lab frame).
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct DepositedPoint {
    /// x on the plate in m.
    pub x_m: f64,
    /// y on the plate in m.
    pub y_m: f64,
    /// Time the vertex stuck, in s.
    pub t_s: f64,
    /// Radius of the deposited thread there, in m.
    pub radius_m: f64,
}

/// Where the thread touches the plate now (the most recently stuck vertex), lab frame.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct ContactPoint {
    /// x in m.
    pub x_m: f64,
    /// y in m.
    pub y_m: f64,
    /// Thread radius at the contact in m.
    pub radius_m: f64,
}

/// Counters and conservation figures.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct SimStats {
    /// Accepted steps.
    pub steps: u64,
    /// Rejected (halved and retried) steps.
    pub rejected_steps: u64,
    /// Mean number of vertices in the solve over the accepted steps.
    pub mean_active_nodes: f64,
    /// Vertices in the solve now.
    pub active_nodes: usize,
    /// Last accepted time step in s.
    pub last_dt_s: f64,
    /// Fluid volume created at the nozzle so far (including the initial thread), m³.
    pub emitted_volume_m3: f64,
    /// Fluid volume in the solve, m³.
    pub thread_volume_m3: f64,
    /// Fluid volume that left the solve with the deposited curve, m³.
    pub deposited_volume_m3: f64,
    /// |thread + deposited − emitted| / emitted.
    pub volume_error_rel: f64,
}

/// One vertex and a free-form custom thread, for tests and experiments without a nozzle.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ThreadSpec {
    /// Vertex positions in m (at least 2).
    pub points_m: Vec<[f64; 3]>,
    /// Vertex velocities in m/s (empty = zero).
    pub velocities_m_s: Vec<[f64; 3]>,
    /// Edge radii in m (one per edge); sets each edge's volume.
    pub radii_m: Vec<f64>,
    /// Edge spins in rad/s (empty = zero).
    pub spins_rad_s: Vec<f64>,
    /// Vertices whose velocity is prescribed (kept at its initial value).
    pub fixed_vertices: Vec<usize>,
    /// Edges whose spin is prescribed (kept at its initial value).
    pub fixed_spins: Vec<usize>,
    /// Whether the plate z = 0 is present (vertices stick to it).
    pub plate: bool,
}

/// State of one vertex of the thread.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum VertexKind {
    /// Moves freely.
    Free,
    /// Inside the nozzle, at distance `s_m` along the extrusion direction from the exit
    /// (negative: inside). Prescribed.
    Nozzle {
        /// Distance from the exit along d, m.
        s_m: f64,
    },
    /// Stuck to the plate since `t_s`. Moves with the plate.
    Stuck {
        /// Time of sticking, s.
        t_s: f64,
    },
    /// Prescribed constant velocity (custom threads).
    Fixed,
}

/// A vertex as reported by [`Simulation::vertices`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VertexState {
    /// Position in m.
    pub x_m: [f64; 3],
    /// Velocity in m/s.
    pub v_m_s: [f64; 3],
    /// Radius of the thread at the vertex (mean of the adjacent edges), m.
    pub radius_m: f64,
    /// Its state.
    pub kind: VertexKind,
}

#[derive(Debug, Clone, Copy)]
struct Node {
    x: V3,
    v: V3,
    kind: VertexKind,
    /// Volume of the edge from this node to the next one (0 on the top node).
    vol: f64,
    /// Spin of that edge, rad/s.
    spin: f64,
    /// Whether that spin is prescribed.
    spin_fixed: bool,
    /// Thread radius at the vertex when it stuck (the deposited radius), m.
    stick_radius: f64,
}

impl Node {
    fn is_free(&self) -> bool {
        matches!(self.kind, VertexKind::Free)
    }
    fn is_stuck(&self) -> bool {
        matches!(self.kind, VertexKind::Stuck { .. })
    }
}

#[derive(Debug, Clone, Copy, Default)]
struct EdgeGeo {
    len: f64,
    t: V3,
    radius: f64,
}

/// Scratch buffers reused by every step (no allocation per step). Not part of the state:
/// cloning gives empty buffers.
#[derive(Debug, Default)]
struct Workspace {
    band: BandMatrix,
    rhs: Vec<f64>,
    presc: Vec<Option<f64>>,
    geo: Vec<EdgeGeo>,
    pos: Vec<V3>,
    sol: Vec<f64>,
    /// Positions at the start of the last accepted step (same indices until the next remesh).
    start: Vec<V3>,
}

impl Clone for Workspace {
    fn clone(&self) -> Self {
        Self::default()
    }
}

/// Why a step attempt was rejected (it is then retried at half the step).
struct Reject(String);

/// Prefix of a rejection cause that is reported as `SimError::NonFinite`.
const NON_FINITE: &str = "non-finite";

/// How many of the latest deposited points measure the deposit's bend near the contact.
const CONTACT_BEND_POINTS: usize = 18;

/// Largest laid thread radius, as a fraction of the nozzle height, before the run stops as not
/// slender.
const SLENDER_HEIGHT_FRACTION: f64 = 0.25;

/// How many finalised points the deposit-resolution check measures at a time.
pub const DEPOSIT_CHECK_POINTS: usize = 64;

/// The viscous-thread simulation. `Clone` is the snapshot: it copies the whole state (thread,
/// nozzle, time, deposited curve, counters).
#[derive(Debug, Clone)]
pub struct Simulation {
    params: SimParams,
    nodes: VecDeque<Node>,
    finalised: Vec<DepositedPoint>,
    pose: NozzlePose,
    t: f64,
    dt_next: f64,
    nozzle: bool,
    plate: bool,
    remesh: bool,
    vol_emitted: f64,
    vol_deposited: f64,
    steps: u64,
    rejected: u64,
    active_sum: f64,
    last_dt: f64,
    /// Arc length of the finalised part of the deposited curve, m.
    finalised_length: f64,
    /// Radius and height of the thinnest free edge at the last step.
    thinnest: (f64, f64),
    /// The nozzle jitter's random stream (part of the state: a snapshot restores it).
    jitter: ChaCha8Rng,
    /// Finalised points at the last deposit-resolution check.
    deposit_checked: usize,
    ws: Workspace,
}

impl Simulation {
    /// A thread hanging from a nozzle at `initial_pose`, started from the steady-jet profile
    /// (physics.md §4.1) reaching the plate, with a tiny lateral offset so that it coils.
    pub fn new(params: SimParams, initial_pose: NozzlePose) -> Result<Self, SimError> {
        params.validate()?;
        params.check_height_resolved(initial_pose.z_m, 0.0)?;
        check_pose(&initial_pose, params.nozzle.radius_m, 0.0).map_err(|reason| {
            SimError::InvalidParameter {
                field: "initial_pose".into(),
                reason,
            }
        })?;
        let a0 = params.nozzle.radius_m;
        let u0 = params.extrusion_speed_m_s();
        let l0 = params.emit_edge_m();
        let q = params.nozzle.flow_rate_m3_s;
        let nu = params.fluid.viscosity_pa_s / params.fluid.density_kg_m3;
        let h = initial_pose.z_m;
        let p = initial_pose.position();
        let d = initial_pose.direction();
        let edge_vol = PI * a0 * a0 * l0;
        let capillary = if params.surface_tension {
            PI * params.fluid.surface_tension_n_m / (6.0 * params.fluid.viscosity_pa_s * q)
                * (q / PI).sqrt()
        } else {
            0.0
        };
        let profile = JetProfile::solve(u0, nu, params.gravity_m_s2.max(1e-6), h, capillary);

        // Top-down list; each node carries the volume of the edge *above* it (so that after
        // reversal node i holds the edge from i to i+1).
        let mut nodes_top_down: Vec<Node> = Vec::new();
        // Two nozzle vertices at s = -l0 and 0.
        for (s, vol) in [(-l0, 0.0), (0.0, edge_vol)] {
            nodes_top_down.push(Node {
                x: add(p, scale(d, s)),
                v: scale(d, u0),
                kind: VertexKind::Nozzle { s_m: s },
                vol,
                spin: 0.0,
                spin_fixed: true,
                stick_radius: 0.0,
            });
        }
        // Free vertices at travel times below the exit (Lagrangian: an edge's volume is Q times
        // its travel time), at most l0/U0 apart and short enough (half the longest edge) that
        // the jet's speed profile is sampled, not interpolated by later splits.
        let tau = l0 / u0;
        let half_max = 0.5 * params.max_edge_m();
        let mut s = 0.0;
        let offset = params.numerics.initial_offset_radii * a0;
        loop {
            let dtau_edge = tau.min(half_max / profile.speed_at(s));
            // Integrate ds/dτ = U(s) over the edge's travel time (RK4, 8 substeps).
            let sub_n = 8;
            let dtau = dtau_edge / sub_n as f64;
            for _ in 0..sub_n {
                let k1 = profile.speed_at(s);
                let k2 = profile.speed_at(s + 0.5 * dtau * k1);
                let k3 = profile.speed_at(s + 0.5 * dtau * k2);
                let k4 = profile.speed_at(s + dtau * k3);
                s += dtau / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
            }
            let u = profile.speed_at(s);
            let radius = (q / (PI * u)).sqrt();
            let mut z = h - s;
            let reached = z <= radius;
            if reached {
                z = radius;
            }
            let frac = 1.0 - z / h;
            // Offset out of every vertical plane through the nozzle, so that the thread coils
            // instead of folding in a plane.
            let lateral = offset * frac * frac;
            nodes_top_down.push(Node {
                x: [p[0] + lateral, p[1] + lateral * frac, z],
                v: [0.0, 0.0, -u],
                kind: VertexKind::Free,
                vol: q * dtau_edge,
                spin: 0.0,
                spin_fixed: false,
                stick_radius: 0.0,
            });
            if reached || nodes_top_down.len() > params.numerics.max_vertices {
                break;
            }
        }
        if nodes_top_down.len() > params.numerics.max_vertices {
            return Err(SimError::TooManyVertices {
                t_s: 0.0,
                count: nodes_top_down.len(),
            });
        }
        let belt = params.substrate_velocity_m_s;
        let mut nodes: VecDeque<Node> = nodes_top_down.into_iter().rev().collect();
        let n = nodes.len();
        for (i, node) in nodes.iter_mut().enumerate() {
            // Only the edge between the two nozzle vertices has a prescribed spin.
            node.spin_fixed = i + 2 == n;
        }
        nodes[0].kind = VertexKind::Stuck { t_s: 0.0 };
        nodes[0].stick_radius =
            (nodes[0].vol / (PI * norm(sub(nodes[1].x, nodes[0].x)).max(1e-12))).sqrt();
        nodes[0].v = [belt[0], belt[1], 0.0];
        let mut sim = Self::assemble_state(params, nodes, initial_pose, true, true);
        sim.vol_emitted = sim.thread_volume();
        for _ in 0..12 {
            if !sim.remesh_pass() {
                break;
            }
        }
        Ok(sim)
    }

    /// A custom thread without nozzle (for validation and experiments): positions, radii,
    /// prescribed vertices and spins. No emission and no remeshing; sticking only with
    /// `spec.plate`.
    pub fn from_thread(params: SimParams, spec: &ThreadSpec) -> Result<Self, SimError> {
        params.validate()?;
        let n = spec.points_m.len();
        if n < 2 {
            return Err(SimError::invalid("points_m", "needs at least 2 points"));
        }
        if spec.radii_m.len() != n - 1 {
            return Err(SimError::invalid("radii_m", "needs one radius per edge"));
        }
        if !spec.velocities_m_s.is_empty() && spec.velocities_m_s.len() != n {
            return Err(SimError::invalid(
                "velocities_m_s",
                "needs one velocity per point",
            ));
        }
        if !spec.spins_rad_s.is_empty() && spec.spins_rad_s.len() != n - 1 {
            return Err(SimError::invalid("spins_rad_s", "needs one spin per edge"));
        }
        let mut nodes = VecDeque::with_capacity(n);
        for i in 0..n {
            let x = spec.points_m[i];
            if !vec3::is_finite(x) {
                return Err(SimError::invalid(
                    "points_m",
                    format!("point {i} is not finite"),
                ));
            }
            let (vol, spin) = if i + 1 < n {
                let r = spec.radii_m[i];
                if !(r.is_finite() && r > 0.0) {
                    return Err(SimError::invalid(
                        "radii_m",
                        format!("radius {i} must be > 0"),
                    ));
                }
                let len = norm(sub(spec.points_m[i + 1], x));
                if len.is_nan() || len <= 0.0 {
                    return Err(SimError::invalid(
                        "points_m",
                        format!("edge {i} has zero length"),
                    ));
                }
                (
                    PI * r * r * len,
                    spec.spins_rad_s.get(i).copied().unwrap_or(0.0),
                )
            } else {
                (0.0, 0.0)
            };
            nodes.push_back(Node {
                x,
                v: spec.velocities_m_s.get(i).copied().unwrap_or([0.0; 3]),
                kind: if spec.fixed_vertices.contains(&i) {
                    VertexKind::Fixed
                } else {
                    VertexKind::Free
                },
                vol,
                spin,
                spin_fixed: spec.fixed_spins.contains(&i),
                stick_radius: 0.0,
            });
        }
        let mut sim =
            Self::assemble_state(params, nodes, NozzlePose::at_height(1.0), false, spec.plate);
        sim.remesh = false;
        sim.vol_emitted = sim.thread_volume();
        Ok(sim)
    }

    fn assemble_state(
        params: SimParams,
        nodes: VecDeque<Node>,
        pose: NozzlePose,
        nozzle: bool,
        plate: bool,
    ) -> Self {
        let dt0 = params
            .numerics
            .dt_s
            .unwrap_or(params.numerics.dt_max_s.min(1e-3));
        Self {
            params,
            nodes,
            finalised: Vec::new(),
            pose,
            t: 0.0,
            dt_next: dt0,
            nozzle,
            plate,
            remesh: true,
            vol_emitted: 0.0,
            vol_deposited: 0.0,
            steps: 0,
            rejected: 0,
            active_sum: 0.0,
            last_dt: 0.0,
            finalised_length: 0.0,
            thinnest: (f64::INFINITY, 0.0),
            jitter: ChaCha8Rng::seed_from_u64(params.numerics.jitter_seed),
            deposit_checked: 0,
            ws: Workspace::default(),
        }
    }

    /// The parameters.
    pub fn params(&self) -> &SimParams {
        &self.params
    }

    /// Simulated time in s.
    pub fn time_s(&self) -> f64 {
        self.t
    }

    /// Current nozzle pose.
    pub fn nozzle(&self) -> NozzlePose {
        self.pose
    }

    /// Integrate for `duration_s` holding the nozzle velocity constant (many internal steps,
    /// automatic or fixed dt, halved and retried on rejection).
    pub fn advance(&mut self, velocity: NozzleVelocity, duration_s: f64) -> Result<(), SimError> {
        for (i, v) in velocity.iter().enumerate() {
            if !v.is_finite() {
                return Err(SimError::invalid(
                    &format!("velocity[{i}]"),
                    "must be finite",
                ));
            }
        }
        if !(duration_s.is_finite() && duration_s >= 0.0) {
            return Err(SimError::invalid(
                "duration_s",
                format!("must be finite and >= 0, got {duration_s}"),
            ));
        }
        // The nozzle may have risen since the last call (a z velocity).
        self.params.check_height_resolved(self.pose.z_m, self.t)?;
        let t_end = self.t + duration_s;
        let eps = 1e-12 * t_end.abs().max(1.0);
        let budget = (self.params.numerics.max_steps_per_s * duration_s).ceil() as u64 + 16;
        let steps_at_start = self.steps + self.rejected;
        while self.t < t_end - eps {
            if self.steps + self.rejected - steps_at_start > budget {
                return Err(SimError::NoConvergence {
                    t_s: self.t,
                    dt_s: self.last_dt,
                    cause: format!("step budget of {budget} steps for {duration_s} s exhausted"),
                });
            }
            let remaining = t_end - self.t;
            let wanted = self.params.numerics.dt_s.unwrap_or(self.dt_next);
            // Equal pieces up to the end of this advance; up to 25% over the wanted step when
            // that saves a step (a 0.01 s control period with a 9.5 ms automatic step is one
            // step, not two).
            let pieces = (remaining / wanted - 0.25).ceil().max(1.0);
            let mut dt = remaining / pieces;
            loop {
                match self.try_step(&velocity, dt) {
                    Ok(()) => break,
                    Err(Reject(cause)) => {
                        self.rejected += 1;
                        let next = 0.5 * dt;
                        if next < self.params.numerics.dt_min_s {
                            return Err(if cause.starts_with(NON_FINITE) {
                                SimError::NonFinite {
                                    t_s: self.t,
                                    what: cause,
                                }
                            } else {
                                SimError::NoConvergence {
                                    t_s: self.t,
                                    dt_s: dt,
                                    cause,
                                }
                            });
                        }
                        dt = next;
                        self.dt_next = self.dt_next.min(dt);
                    }
                }
            }
            if t_end - self.t <= eps {
                self.t = t_end;
            }
            self.after_step()?;
        }
        Ok(())
    }

    /// Take exactly one step of `dt_s` with a still nozzle (custom threads and tests); a
    /// rejected step is an error here, not retried.
    pub fn step_dt(&mut self, dt_s: f64) -> Result<(), SimError> {
        if !(dt_s.is_finite() && dt_s > 0.0) {
            return Err(SimError::invalid("dt_s", "must be finite and > 0"));
        }
        self.try_step(&[0.0; 5], dt_s)
            .map_err(|Reject(cause)| SimError::NoConvergence {
                t_s: self.t,
                dt_s,
                cause,
            })?;
        self.after_step()
    }

    fn after_step(&mut self) -> Result<(), SimError> {
        if self.nozzle {
            self.emit();
        }
        if self.plate {
            self.stick();
            self.remove_deposited();
            self.check_deposit_resolution()?;
            self.check_slender()?;
        }
        if self.remesh {
            self.remesh_pass();
        }
        self.ws.start.clear();
        if self.nozzle && self.thinnest.0 < BREAKUP_RADIUS_FRACTION * self.params.nozzle.radius_m {
            let (radius_m, z_m) = self.thinnest;
            let capillary =
                self.params.surface_tension && self.params.fluid.surface_tension_n_m > 0.0;
            if !capillary {
                let n = &self.params.numerics;
                return Err(SimError::UnderResolved {
                    t_s: self.t,
                    reason: format!(
                        "the thread necked to radius {radius_m:e} m at height {z_m} m (below {BREAKUP_RADIUS_FRACTION} of the nozzle radius) without surface tension, which a viscous thread cannot do in finite time: the neck is numerical"
                    ),
                    refine: format!(
                        "numerics.deformation_per_step (now {}), numerics.max_edge_m (now {:e} m) and numerics.emit_edge_m (now {:e} m), e.g. all halved",
                        n.deformation_per_step,
                        self.params.max_edge_m(),
                        self.params.emit_edge_m()
                    ),
                });
            }
            return Err(SimError::Breakup {
                t_s: self.t,
                z_m,
                radius_m,
            });
        }
        if self.nodes.len() > self.params.numerics.max_vertices {
            return Err(SimError::TooManyVertices {
                t_s: self.t,
                count: self.nodes.len(),
            });
        }
        if self.nozzle {
            check_pose(&self.pose, self.params.nozzle.radius_m, self.t).map_err(|reason| {
                SimError::InvalidPose {
                    t_s: self.t,
                    reason,
                }
            })?;
        }
        Ok(())
    }

    /// Edge geometry from positions `ws.pos`.
    fn compute_geometry(&mut self) {
        let n = self.nodes.len();
        self.ws.geo.clear();
        for e in 0..n - 1 {
            let d = sub(self.ws.pos[e + 1], self.ws.pos[e]);
            let len = norm(d).max(1e-12);
            let t = scale(d, 1.0 / len);
            let radius = (self.nodes[e].vol / (PI * len)).sqrt();
            self.ws.geo.push(EdgeGeo { len, t, radius });
        }
    }

    /// Assemble and solve one linearised system for the velocities at the end of the step.
    fn solve_velocities(&mut self, dt: f64) -> Result<(), Reject> {
        let n = self.nodes.len();
        let ndof = 4 * n - 1;
        let mu = self.params.fluid.viscosity_pa_s;
        let rho = self.params.fluid.density_kg_m3;
        let gamma = if self.params.surface_tension {
            self.params.fluid.surface_tension_n_m
        } else {
            0.0
        };
        let g = [0.0, 0.0, -self.params.gravity_m_s2];
        let st_implicit = self.params.numerics.surface_tension_implicitness;
        self.compute_geometry();
        let ws = &mut self.ws;
        ws.band.reset(ndof);
        ws.rhs.clear();
        ws.rhs.resize(ndof, 0.0);
        // Inertia and gravity.
        for i in 0..n {
            let v_below = if i > 0 { self.nodes[i - 1].vol } else { 0.0 };
            let m = rho * 0.5 * (v_below + self.nodes[i].vol);
            let node = &self.nodes[i];
            for (k, gk) in g.iter().enumerate() {
                ws.band.add_lower(4 * i + k, 4 * i + k, m);
                ws.rhs[4 * i + k] += m * (node.v[k] + dt * gk);
            }
        }
        // Edges: spin inertia, stretching, surface tension.
        let mut g7 = [0.0; 7];
        for e in 0..n - 1 {
            let geo = ws.geo[e];
            let a2 = geo.radius * geo.radius;
            let spin_mass = rho * 0.5 * PI * a2 * a2 * geo.len;
            ws.band.add_lower(4 * e + 3, 4 * e + 3, spin_mass);
            ws.rhs[4 * e + 3] += spin_mass * self.nodes[e].spin;
            let w = dt * 3.0 * mu * PI * a2 / geo.len;
            g7[..3].copy_from_slice(&scale(geo.t, -1.0));
            g7[3] = 0.0;
            g7[4..].copy_from_slice(&geo.t);
            ws.band.add_rank1(4 * e, &g7, w);
            if gamma > 0.0 {
                // Capillary tension πγ(a + a²·a''): the first term is the long-wave slender-jet
                // force; the second, from the axial curvature of the surface in the Laplace
                // pressure γ(1/a − a''), makes waves with ka > 1 stable as on a real thread
                // (Rayleigh–Plateau growth ∝ 1 − k²a²). Without it every edge-scale radius
                // ripple (emission at the nozzle makes them) grows at γ/(6μa) into beads.
                let curvature = if e > 0 && e + 2 < n {
                    let (gp, gn) = (ws.geo[e - 1], ws.geo[e + 1]);
                    let hm = 0.5 * (gp.len + geo.len);
                    let hp = 0.5 * (geo.len + gn.len);
                    2.0 * ((gn.radius - geo.radius) / hp - (geo.radius - gp.radius) / hm)
                        / (hp + hm)
                } else {
                    0.0
                };
                let tension = PI * gamma * (geo.radius + geo.radius * geo.radius * curvature);
                for k in 0..3 {
                    ws.rhs[4 * e + k] += dt * tension * geo.t[k];
                    ws.rhs[4 * e + 4 + k] -= dt * tension * geo.t[k];
                }
                let wt = st_implicit * dt * dt * tension / geo.len;
                if wt > 0.0 {
                    let (b1, b2) = vec3::perpendicular_basis(geo.t);
                    for b in [b1, b2] {
                        g7[..3].copy_from_slice(&b);
                        g7[4..].copy_from_slice(&scale(b, -1.0));
                        ws.band.add_rank1(4 * e, &g7, wt);
                    }
                }
            }
        }
        // Bending and twisting at interior vertices.
        let mut g11 = [0.0; 11];
        for i in 1..n - 1 {
            let ep = ws.geo[i - 1];
            let en = ws.geo[i];
            let l = 0.5 * (ep.len + en.len);
            let a = 0.5 * (ep.radius + en.radius);
            let inertia = PI * a.powi(4) / 4.0;
            let w_bend = dt * 3.0 * mu * inertia / l;
            let w_twist = dt * mu * 2.0 * inertia / l;
            let sum = add(ep.t, en.t);
            let sn = norm(sum);
            let tbar = if sn > 1e-6 {
                scale(sum, 1.0 / sn)
            } else {
                en.t
            };
            let (b1, b2) = vec3::perpendicular_basis(tbar);
            for (b, w) in [(b1, w_bend), (b2, w_bend), (tbar, w_twist)] {
                let c_prev = scale(cross(b, ep.t), 1.0 / ep.len);
                let c_next = scale(cross(b, en.t), 1.0 / en.len);
                g11[0..3].copy_from_slice(&c_prev);
                g11[3] = -dot(b, ep.t);
                g11[4..7].copy_from_slice(&scale(add(c_prev, c_next), -1.0));
                g11[7] = dot(b, en.t);
                g11[8..11].copy_from_slice(&c_next);
                ws.band.add_rank1(4 * (i - 1), &g11, w);
            }
        }
        // Prescribed DOFs: move their columns to the right-hand side, then identity rows.
        ws.presc.clear();
        ws.presc.resize(ndof, None);
        for (i, node) in self.nodes.iter().enumerate() {
            if !node.is_free() {
                for k in 0..3 {
                    ws.presc[4 * i + k] = Some(node.v[k]);
                }
            }
            if i + 1 < n && node.spin_fixed {
                ws.presc[4 * i + 3] = Some(node.spin);
            }
        }
        for k in 0..ndof {
            if let Some(u) = ws.presc[k] {
                let lo = k.saturating_sub(crate::band::HALF_BANDWIDTH);
                let hi = (k + crate::band::HALF_BANDWIDTH).min(ndof - 1);
                for j in lo..=hi {
                    if j != k && ws.presc[j].is_none() {
                        ws.rhs[j] -= ws.band.get(j, k) * u;
                    }
                }
            }
        }
        for k in 0..ndof {
            if let Some(u) = ws.presc[k] {
                ws.band.set_identity_row(k);
                ws.rhs[k] = u;
            }
        }
        if let Err(row) = ws.band.factor() {
            return Err(Reject(format!("non-positive pivot at DOF {row}")));
        }
        ws.sol.clear();
        ws.sol.extend_from_slice(&ws.rhs);
        ws.band.solve_in_place(&mut ws.sol);
        if ws.sol.iter().any(|v| !v.is_finite()) {
            return Err(Reject(format!("{NON_FINITE} velocities")));
        }
        Ok(())
    }

    /// One step attempt; on success the state is advanced by dt.
    fn try_step(&mut self, vel: &NozzleVelocity, dt: f64) -> Result<(), Reject> {
        let n = self.nodes.len();
        let u0 = self.params.extrusion_speed_m_s();
        let new_pose = self.pose.moved(vel, dt);
        let p_new = new_pose.position();
        let d_new = new_pose.direction();
        let belt = self.params.substrate_velocity_m_s;
        // Prescribed velocities for this step.
        for node in self.nodes.iter_mut() {
            match node.kind {
                VertexKind::Nozzle { s_m } => {
                    let target = add(p_new, scale(d_new, s_m + u0 * dt));
                    node.v = scale(sub(target, node.x), 1.0 / dt);
                }
                VertexKind::Stuck { .. } => node.v = [belt[0], belt[1], 0.0],
                VertexKind::Free | VertexKind::Fixed => {}
            }
        }
        self.ws.pos.clear();
        self.ws.pos.extend(self.nodes.iter().map(|nd| nd.x));
        let iterations = self.params.numerics.iterations;
        for it in 0..iterations {
            self.solve_velocities(dt)?;
            if it + 1 < iterations {
                for i in 0..n {
                    let v = [
                        self.ws.sol[4 * i],
                        self.ws.sol[4 * i + 1],
                        self.ws.sol[4 * i + 2],
                    ];
                    self.ws.pos[i] = add(self.nodes[i].x, scale(v, dt));
                }
            }
        }
        // Deformation check with the new velocities (edges with a free end).
        let mut max_rate: f64 = 0.0;
        let mut worst = (0, 0.0);
        for e in 0..n - 1 {
            if !(self.nodes[e].is_free() || self.nodes[e + 1].is_free()) {
                continue;
            }
            let dv = [
                self.ws.sol[4 * e + 4] - self.ws.sol[4 * e],
                self.ws.sol[4 * e + 5] - self.ws.sol[4 * e + 1],
                self.ws.sol[4 * e + 6] - self.ws.sol[4 * e + 2],
            ];
            let len = norm(sub(self.nodes[e + 1].x, self.nodes[e].x)).max(1e-12);
            let rate = norm(dv) / len;
            if rate > max_rate {
                max_rate = rate;
                worst = (e, len);
            }
        }
        // Pinch-off: the thinnest edge with a free end at the start of this step.
        let mut thinnest = (f64::INFINITY, 0.0);
        for e in 0..n - 1 {
            if (self.nodes[e].is_free() || self.nodes[e + 1].is_free())
                && self.ws.geo[e].radius < thinnest.0
            {
                thinnest = (
                    self.ws.geo[e].radius,
                    0.5 * (self.nodes[e].x[2] + self.nodes[e + 1].x[2]),
                );
            }
        }
        self.thinnest = thinnest;
        let limit = (10.0 * self.params.numerics.deformation_per_step).min(0.5);
        if max_rate * dt > limit {
            return Err(Reject(format!(
                "edge {} of {} (length {:.3e} m, {:?}-{:?}) deforms by {:.3} of its length in one step (limit {limit})",
                worst.0,
                n - 1,
                worst.1,
                self.nodes[worst.0].kind,
                self.nodes[worst.0 + 1].kind,
                max_rate * dt
            )));
        }
        // Accept.
        self.ws.start.clear();
        self.ws.start.extend(self.nodes.iter().map(|nd| nd.x));
        for (i, node) in self.nodes.iter_mut().enumerate() {
            let v = [
                self.ws.sol[4 * i],
                self.ws.sol[4 * i + 1],
                self.ws.sol[4 * i + 2],
            ];
            match node.kind {
                VertexKind::Nozzle { s_m } => {
                    let s = s_m + u0 * dt;
                    node.x = add(p_new, scale(d_new, s));
                    node.kind = VertexKind::Nozzle { s_m: s };
                }
                _ => {
                    node.v = v;
                    node.x = add(node.x, scale(v, dt));
                }
            }
            if i + 1 < n {
                node.spin = self.ws.sol[4 * i + 3];
            }
        }
        self.pose = new_pose;
        self.t += dt;
        self.steps += 1;
        self.active_sum += n as f64;
        self.last_dt = dt;
        let auto = if max_rate > 0.0 {
            self.params.numerics.deformation_per_step / max_rate
        } else {
            f64::INFINITY
        };
        self.dt_next = auto
            .min(self.params.numerics.dt_max_s)
            .min(2.0 * dt)
            .max(self.params.numerics.dt_min_s);
        Ok(())
    }

    /// Release the lower nozzle vertex once it is half an emitted edge past the exit and add a
    /// new one at the top.
    fn emit(&mut self) {
        let l0 = self.params.emit_edge_m();
        let a0 = self.params.nozzle.radius_m;
        let n = self.nodes.len();
        if n < 2 {
            return;
        }
        let VertexKind::Nozzle { s_m: s_low } = self.nodes[n - 2].kind else {
            return;
        };
        if s_low < 0.5 * l0 {
            return;
        }
        self.nodes[n - 2].kind = VertexKind::Free;
        self.nodes[n - 2].spin_fixed = false;
        let d = self.pose.direction();
        let jitter = self.params.numerics.nozzle_jitter_rel * self.params.extrusion_speed_m_s();
        if jitter > 0.0 {
            // Uniform in a disc perpendicular to the nozzle axis d.
            let helper = if d[2].abs() < 0.9 {
                [0.0, 0.0, 1.0]
            } else {
                [1.0, 0.0, 0.0]
            };
            let e1 = scale(cross(d, helper), 1.0 / norm(cross(d, helper)));
            let e2 = cross(d, e1);
            let angle = self.jitter.random_range(0.0..2.0 * PI);
            let r = jitter * self.jitter.random::<f64>().sqrt();
            let kick = add(scale(e1, r * angle.cos()), scale(e2, r * angle.sin()));
            self.nodes[n - 2].v = add(self.nodes[n - 2].v, kick);
        }
        let VertexKind::Nozzle { s_m: s_top } = self.nodes[n - 1].kind else {
            return;
        };
        let s_new = s_top - l0;
        let vol = PI * a0 * a0 * l0;
        let top_v = self.nodes[n - 1].v;
        self.nodes[n - 1].vol = vol;
        self.nodes[n - 1].spin = 0.0;
        self.nodes[n - 1].spin_fixed = true;
        self.nodes.push_back(Node {
            x: add(self.pose.position(), scale(d, s_new)),
            v: top_v,
            kind: VertexKind::Nozzle { s_m: s_new },
            vol: 0.0,
            spin: 0.0,
            spin_fixed: false,
            stick_radius: 0.0,
        });
        self.vol_emitted += vol;
    }

    fn vertex_radius(&self, i: usize) -> f64 {
        let n = self.nodes.len();
        let edge_radius = |e: usize| {
            let len = norm(sub(self.nodes[e + 1].x, self.nodes[e].x)).max(1e-12);
            (self.nodes[e].vol / (PI * len)).sqrt()
        };
        match (i > 0, i + 1 < n) {
            (true, true) => 0.5 * (edge_radius(i - 1) + edge_radius(i)),
            (true, false) => edge_radius(i - 1),
            (false, true) => edge_radius(i),
            (false, false) => 0.0,
        }
    }

    /// Any free vertex whose height reaches its radius sticks (physics.md §4.2: sticking only
    /// the lowest one lets the thread pile up unstuck).
    fn stick(&mut self) {
        let belt = self.params.substrate_velocity_m_s;
        let n = self.nodes.len();
        for i in 0..n {
            if !self.nodes[i].is_free() {
                continue;
            }
            let a = self.vertex_radius(i);
            // A free vertex between two stuck ones lies on the plate: stick it too, or it
            // would keep the older stuck vertices in the solve.
            let sandwiched =
                i > 0 && i + 1 < n && self.nodes[i - 1].is_stuck() && self.nodes[i + 1].is_stuck();
            if self.nodes[i].x[2] <= STICK_TOLERANCE * a || sandwiched {
                // Touch-down point: where the straight path of this step crossed the contact
                // height, not where the step ended (removes an O(dt) error in the coil radius).
                let start = self.ws.start.get(i).copied();
                let node = &mut self.nodes[i];
                if let Some(x_old) = start {
                    let h_old = x_old[2] - STICK_TOLERANCE * a;
                    let h_new = node.x[2] - STICK_TOLERANCE * a;
                    if h_old > 0.0 && h_new < h_old {
                        let f = (h_old / (h_old - h_new)).clamp(0.0, 1.0);
                        node.x[0] = x_old[0] + f * (node.x[0] - x_old[0]);
                        node.x[1] = x_old[1] + f * (node.x[1] - x_old[1]);
                    }
                }
                node.x[2] = a;
                node.v = [belt[0], belt[1], 0.0];
                node.kind = VertexKind::Stuck { t_s: self.t };
                node.stick_radius = a;
            }
        }
        // Below the K most recent stuck vertices (chain order) the thread has been laid over:
        // a free vertex left there (hovering just above the plate) is stuck where it is, so
        // that the solve stays bounded.
        let keep = self.params.numerics.stuck_kept;
        let mut seen = 0;
        for i in (0..n).rev() {
            if self.nodes[i].is_stuck() {
                seen += 1;
            } else if seen >= keep && self.nodes[i].is_free() {
                let a = self.vertex_radius(i);
                let node = &mut self.nodes[i];
                node.x[2] = node.x[2].min(a);
                node.v = [belt[0], belt[1], 0.0];
                node.kind = VertexKind::Stuck { t_s: self.t };
                node.stick_radius = a;
            }
        }
        for i in 0..n.saturating_sub(1) {
            if self.nodes[i].is_stuck() && self.nodes[i + 1].is_stuck() && !self.nodes[i].spin_fixed
            {
                self.nodes[i].spin_fixed = true;
                self.nodes[i].spin = 0.0;
            }
        }
    }

    /// Stuck vertices below the last K leave the solve and join the deposited curve.
    fn remove_deposited(&mut self) {
        let keep = self.params.numerics.stuck_kept;
        let prefix = self.nodes.iter().take_while(|nd| nd.is_stuck()).count();
        if prefix <= keep {
            return;
        }
        for _ in 0..(prefix - keep) {
            let point = self.deposited_point(0);
            let node = self.nodes.pop_front().expect("prefix is non-empty");
            self.vol_deposited += node.vol;
            if let Some(last) = self.finalised.last() {
                self.finalised_length += (point.x_m - last.x_m).hypot(point.y_m - last.y_m);
            }
            self.finalised.push(point);
        }
    }

    /// Deposited point for stuck node i, in the plate frame.
    fn deposited_point(&self, i: usize) -> DepositedPoint {
        let node = &self.nodes[i];
        let belt = self.params.substrate_velocity_m_s;
        let t_s = match node.kind {
            VertexKind::Stuck { t_s } => t_s,
            _ => self.t,
        };
        // Frozen at sticking, so that a point never changes once deposited.
        let radius_m = node.stick_radius;
        DepositedPoint {
            x_m: node.x[0] - belt[0] * self.t,
            y_m: node.x[1] - belt[1] * self.t,
            t_s,
            radius_m,
        }
    }

    /// Longest allowed edge at height z for an edge of radius a whose thread has the local
    /// radius of curvature `bend_radius` (infinite when straight).
    fn max_edge_at(&self, z: f64, a: f64, bend_radius: f64, contact_bend_m: f64) -> f64 {
        let far = self
            .params
            .max_edge_m()
            .min(self.params.numerics.far_edge_radii * a)
            .max(self.params.min_edge_m());
        let zr = self
            .params
            .numerics
            .refine_height_m
            .unwrap_or((0.06 * self.pose.z_m).max(3e-3));
        // Near the plate the thread is about to be laid along the deposit's curve: with
        // `resolve_deposit_bend` (else `contact_bend_m` is infinite) edges there resolve the
        // deposit's own bend (a coil of radius R gets edges <= θ·R before they touch down), not
        // only the falling thread's, which is still straight just above a fast, tight coil.
        let bend_radius = if z <= 2.0 * zr {
            bend_radius.min(contact_bend_m)
        } else {
            bend_radius
        };
        let by_turn = self.params.numerics.max_turn_rad * bend_radius;
        let near = (self.params.numerics.near_edge_radii * a)
            .max(by_turn)
            .max(self.params.min_edge_m())
            .min(far);
        if z <= zr {
            near
        } else if z >= 2.0 * zr {
            far
        } else {
            let f = (z - zr) / zr;
            near + (far - near) * f
        }
    }

    /// Median radius of curvature, in the plate's plane, of the most recently laid part of the
    /// deposit (its last `CONTACT_BEND_POINTS` finalised points): the coil radius in a steady
    /// coil, infinite on a straight trace, before anything is laid, or without
    /// `numerics.resolve_deposit_bend`.
    fn contact_bend_radius(&self) -> f64 {
        if !self.params.numerics.resolve_deposit_bend {
            return f64::INFINITY;
        }
        // Only the finalised deposit: the stuck vertices still in the solve include the
        // start-up contact, whose bends are not the laid pattern's. The median, not the
        // smallest: one wiggle must not refine the mesh for a step and coarsen it the next
        // (that churn adds noise of its own).
        let tail = &self.finalised[self.finalised.len().saturating_sub(CONTACT_BEND_POINTS)..];
        let mut radii = [f64::INFINITY; CONTACT_BEND_POINTS];
        let mut count = 0;
        for w in tail.windows(3) {
            let (a, b, c) = (
                [w[0].x_m, w[0].y_m],
                [w[1].x_m, w[1].y_m],
                [w[2].x_m, w[2].y_m],
            );
            if let Some(angle) = turning_angle(a, b, c) {
                let voronoi =
                    0.5 * ((b[0] - a[0]).hypot(b[1] - a[1]) + (c[0] - b[0]).hypot(c[1] - b[1]));
                radii[count] = if angle > 0.0 {
                    voronoi / angle
                } else {
                    f64::INFINITY
                };
                count += 1;
            }
        }
        if count == 0 {
            return f64::INFINITY;
        }
        let radii = &mut radii[..count];
        radii.sort_by(f64::total_cmp);
        radii[count / 2]
    }

    /// The thread where it lies on the plate (the stuck vertices still in the solve) is
    /// thinner than a quarter of the nozzle's height.
    fn check_slender(&self) -> Result<(), SimError> {
        if !self.nozzle {
            return Ok(());
        }
        // The thread's radius now (it can thicken after sticking, as a heap grows), at the
        // vertices laid during the run (the initial contact's radius is not a laid one).
        let widest = (0..self.nodes.len())
            .take_while(|&i| self.nodes[i].is_stuck())
            .filter(|&i| matches!(self.nodes[i].kind, VertexKind::Stuck { t_s } if t_s > 0.0))
            .map(|i| self.vertex_radius(i))
            .fold(0.0, f64::max);
        if widest > SLENDER_HEIGHT_FRACTION * self.pose.z_m {
            return Err(SimError::NotSlender {
                t_s: self.t,
                radius_m: widest,
                height_m: self.pose.z_m,
            });
        }
        Ok(())
    }

    /// Every `DEPOSIT_CHECK_POINTS` finalised points: the median turning angle per point of
    /// the latest ones against `numerics.max_deposit_turn_rad`.
    fn check_deposit_resolution(&mut self) -> Result<(), SimError> {
        let n = self.finalised.len();
        if n < self.deposit_checked + DEPOSIT_CHECK_POINTS || n < DEPOSIT_CHECK_POINTS + 2 {
            return Ok(());
        }
        self.deposit_checked = n;
        let tail = &self.finalised[n - DEPOSIT_CHECK_POINTS - 2..];
        let mut angles: Vec<f64> = tail
            .windows(3)
            .filter_map(|w| {
                turning_angle(
                    [w[0].x_m, w[0].y_m],
                    [w[1].x_m, w[1].y_m],
                    [w[2].x_m, w[2].y_m],
                )
            })
            .collect();
        if angles.len() < DEPOSIT_CHECK_POINTS / 2 {
            return Ok(());
        }
        let mid = angles.len() / 2;
        let median = *angles.select_nth_unstable_by(mid, f64::total_cmp).1;
        let limit = self.params.numerics.max_deposit_turn_rad;
        if median > limit {
            let n = &self.params.numerics;
            return Err(SimError::UnderResolved {
                t_s: self.t,
                reason: format!(
                    "the median turning angle per deposited point is {median:.3} rad over the last {} points, above numerics.max_deposit_turn_rad = {limit} rad (the pattern on the plate is aliased)",
                    angles.len()
                ),
                refine: format!(
                    "numerics.max_edge_m (now {:e} m), numerics.max_turn_rad (now {}), numerics.near_edge_radii (now {}) and numerics.min_edge_m (now {:e} m){}",
                    self.params.max_edge_m(),
                    n.max_turn_rad,
                    n.near_edge_radii,
                    self.params.min_edge_m(),
                    if n.resolve_deposit_bend {
                        ""
                    } else {
                        ", with numerics.resolve_deposit_bend true (now false) so that edges near the plate follow the deposit's bend"
                    }
                ),
            });
        }
        Ok(())
    }

    /// Local radius of curvature at vertex i: Voronoi length over turning angle.
    fn bend_radius_at(&self, i: usize) -> f64 {
        if i == 0 || i + 1 >= self.nodes.len() {
            return f64::INFINITY;
        }
        let e0 = sub(self.nodes[i].x, self.nodes[i - 1].x);
        let e1 = sub(self.nodes[i + 1].x, self.nodes[i].x);
        let (l0, l1) = (norm(e0), norm(e1));
        if l0 <= 0.0 || l1 <= 0.0 {
            return 0.0;
        }
        let cos = (dot(e0, e1) / (l0 * l1)).clamp(-1.0, 1.0);
        let angle = cos.acos();
        if angle <= 0.0 {
            f64::INFINITY
        } else {
            0.5 * (l0 + l1) / angle
        }
    }

    /// Split long free edges and merge short ones; returns whether anything changed.
    fn remesh_pass(&mut self) -> bool {
        let mut changed = false;
        let min_edge = self.params.min_edge_m();
        let contact_bend = self.contact_bend_radius();
        // Split.
        let mut e = 0;
        while e + 1 < self.nodes.len() {
            let (lo, hi) = (self.nodes[e], self.nodes[e + 1]);
            let has_free = lo.is_free() || hi.is_free();
            if has_free {
                let len = norm(sub(hi.x, lo.x));
                let radius = (lo.vol / (PI * len.max(1e-12))).sqrt();
                let zmid = 0.5 * (lo.x[2] + hi.x[2]);
                let bend = self.bend_radius_at(e).min(self.bend_radius_at(e + 1));
                if len > self.max_edge_at(zmid, radius, bend, contact_bend) && len > 2.0 * min_edge
                {
                    let half = 0.5 * lo.vol;
                    self.nodes[e].vol = half;
                    let mid = Node {
                        x: scale(add(lo.x, hi.x), 0.5),
                        v: scale(add(lo.v, hi.v), 0.5),
                        kind: VertexKind::Free,
                        vol: half,
                        spin: lo.spin,
                        spin_fixed: false,
                        stick_radius: 0.0,
                    };
                    self.nodes[e].spin_fixed = false;
                    self.nodes.insert(e + 1, mid);
                    changed = true;
                    e += 2;
                    continue;
                }
            }
            e += 1;
        }
        // Merge: remove free vertex i when both its edges together are short.
        let mut i = 1;
        while i + 1 < self.nodes.len() {
            let (lo, mid, hi) = (self.nodes[i - 1], self.nodes[i], self.nodes[i + 1]);
            if mid.is_free() && (lo.is_free() || hi.is_free()) {
                let l1 = norm(sub(mid.x, lo.x));
                let l2 = norm(sub(hi.x, mid.x));
                let vol = lo.vol + mid.vol;
                let len = l1 + l2;
                let radius = (vol / (PI * len.max(1e-12))).sqrt();
                if len
                    < 0.4 * self.max_edge_at(mid.x[2], radius, self.bend_radius_at(i), contact_bend)
                {
                    let spin = (lo.spin * lo.vol + mid.spin * mid.vol) / vol;
                    self.nodes[i - 1].vol = vol;
                    self.nodes[i - 1].spin = spin;
                    self.nodes.remove(i);
                    changed = true;
                    continue;
                }
            }
            i += 1;
        }
        changed
    }

    fn thread_volume(&self) -> f64 {
        self.nodes.iter().map(|nd| nd.vol).sum()
    }

    /// Every point laid so far, in deposition (chain) order: the finalised ones, then the
    /// settled stuck vertices still in the solve, in the plate's frame. Each read extends the
    /// previous one; a reported point never changes.
    pub fn deposited(&self) -> Vec<DepositedPoint> {
        let mut out = self.finalised.clone();
        self.push_pending(&mut out);
        out
    }

    /// The deposited points from index `from` on (cheap incremental reads for a consumer that
    /// already holds the first `from`).
    pub fn deposited_from(&self, from: usize) -> Vec<DepositedPoint> {
        let mut out = Vec::new();
        if from < self.finalised.len() {
            out.extend_from_slice(&self.finalised[from..]);
            self.push_pending(&mut out);
        } else {
            let mut pending = Vec::new();
            self.push_pending(&mut pending);
            let skip = from - self.finalised.len();
            out.extend(pending.into_iter().skip(skip));
        }
        out
    }

    /// The stuck vertices still in the solve that belong to the settled deposit: the run of
    /// stuck vertices from the plate end up to the first free one. A vertex that touched down
    /// beyond a still-free one is reported once that one has stuck too, so that every read
    /// extends the previous one unchanged.
    fn push_pending(&self, out: &mut Vec<DepositedPoint>) {
        for i in 0..self.settled_pending() {
            out.push(self.deposited_point(i));
        }
    }

    fn settled_pending(&self) -> usize {
        self.nodes.iter().take_while(|nd| nd.is_stuck()).count()
    }

    /// Arc length of the deposited curve (plate frame) in m: the printed length S. O(K).
    pub fn printed_length_m(&self) -> f64 {
        let mut length = self.finalised_length;
        let mut prev = self.finalised.last().map(|p| (p.x_m, p.y_m));
        for i in 0..self.settled_pending() {
            let p = self.deposited_point(i);
            if let Some((x, y)) = prev {
                length += (p.x_m - x).hypot(p.y_m - y);
            }
            prev = Some((p.x_m, p.y_m));
        }
        length
    }

    /// Number of deposited points.
    pub fn deposited_len(&self) -> usize {
        self.finalised.len() + self.settled_pending()
    }

    /// Where the thread touches the plate now: the most recently stuck vertex (lab frame).
    pub fn contact(&self) -> Option<ContactPoint> {
        let mut best: Option<(f64, usize)> = None;
        for (i, nd) in self.nodes.iter().enumerate() {
            if let VertexKind::Stuck { t_s } = nd.kind
                && best.is_none_or(|(tb, ib)| t_s > tb || (t_s == tb && i > ib))
            {
                best = Some((t_s, i));
            }
        }
        best.map(|(_, i)| ContactPoint {
            x_m: self.nodes[i].x[0],
            y_m: self.nodes[i].x[1],
            radius_m: self.vertex_radius(i),
        })
    }

    /// Counters and the volume balance.
    pub fn stats(&self) -> SimStats {
        let thread = self.thread_volume();
        SimStats {
            steps: self.steps,
            rejected_steps: self.rejected,
            mean_active_nodes: if self.steps > 0 {
                self.active_sum / self.steps as f64
            } else {
                self.nodes.len() as f64
            },
            active_nodes: self.nodes.len(),
            last_dt_s: self.last_dt,
            emitted_volume_m3: self.vol_emitted,
            thread_volume_m3: thread,
            deposited_volume_m3: self.vol_deposited,
            volume_error_rel: ((thread + self.vol_deposited - self.vol_emitted) / self.vol_emitted)
                .abs(),
        }
    }

    /// The vertices in the solve, from the plate end up to the nozzle.
    pub fn vertices(&self) -> Vec<VertexState> {
        (0..self.nodes.len())
            .map(|i| VertexState {
                x_m: self.nodes[i].x,
                v_m_s: self.nodes[i].v,
                radius_m: self.vertex_radius(i),
                kind: self.nodes[i].kind,
            })
            .collect()
    }

    /// Fluid volumes of the edges in m³ (edge e joins vertex e and e+1).
    pub fn edge_volumes(&self) -> Vec<f64> {
        let n = self.nodes.len();
        self.nodes.iter().take(n - 1).map(|nd| nd.vol).collect()
    }

    /// Spins of the edges in rad/s (edge e joins vertex e and e+1).
    pub fn edge_spins(&self) -> Vec<f64> {
        let n = self.nodes.len();
        self.nodes.iter().take(n - 1).map(|nd| nd.spin).collect()
    }

    /// Generalised viscous force −D(x)·q̇ at the current state, interleaved per vertex as
    /// [fx, fy, fz, torque about edge tangent, …] (4n − 1 values; N and N·m).
    pub fn viscous_forces(&self) -> Vec<f64> {
        let mut probe = self.clone();
        probe.params.fluid.density_kg_m3 = 0.0;
        probe.params.surface_tension = false;
        probe.ws.pos.extend(probe.nodes.iter().map(|nd| nd.x));
        let n = probe.nodes.len();
        for nd in probe.nodes.iter_mut() {
            nd.kind = VertexKind::Free;
            nd.spin_fixed = false;
        }
        // Assemble D with dt = 1 and no mass; the factorisation result is irrelevant.
        let _ = probe.solve_velocities(1.0);
        let mut q = vec![0.0; 4 * n - 1];
        for (i, nd) in self.nodes.iter().enumerate() {
            q[4 * i..4 * i + 3].copy_from_slice(&nd.v);
            if i + 1 < n {
                q[4 * i + 3] = nd.spin;
            }
        }
        // solve_velocities factored the matrix in place; rebuild D unfactored.
        probe.ws.band.reset(4 * n - 1);
        probe.assemble_viscous_only();
        let mut f = vec![0.0; 4 * n - 1];
        probe.ws.band.mul(&q, &mut f);
        f.iter_mut().for_each(|v| *v = -*v);
        f
    }

    /// D(x) alone (dt = 1) into ws.band, geometry from ws.pos.
    fn assemble_viscous_only(&mut self) {
        let n = self.nodes.len();
        let mu = self.params.fluid.viscosity_pa_s;
        self.compute_geometry();
        let ws = &mut self.ws;
        let mut g7 = [0.0; 7];
        for e in 0..n - 1 {
            let geo = ws.geo[e];
            let w = 3.0 * mu * PI * geo.radius * geo.radius / geo.len;
            g7[..3].copy_from_slice(&scale(geo.t, -1.0));
            g7[3] = 0.0;
            g7[4..].copy_from_slice(&geo.t);
            ws.band.add_rank1(4 * e, &g7, w);
        }
        let mut g11 = [0.0; 11];
        for i in 1..n - 1 {
            let ep = ws.geo[i - 1];
            let en = ws.geo[i];
            let l = 0.5 * (ep.len + en.len);
            let a = 0.5 * (ep.radius + en.radius);
            let inertia = PI * a.powi(4) / 4.0;
            let sum = add(ep.t, en.t);
            let sn = norm(sum);
            let tbar = if sn > 1e-6 {
                scale(sum, 1.0 / sn)
            } else {
                en.t
            };
            let (b1, b2) = vec3::perpendicular_basis(tbar);
            for (b, w) in [
                (b1, 3.0 * mu * inertia / l),
                (b2, 3.0 * mu * inertia / l),
                (tbar, 2.0 * mu * inertia / l),
            ] {
                let c_prev = scale(cross(b, ep.t), 1.0 / ep.len);
                let c_next = scale(cross(b, en.t), 1.0 / en.len);
                g11[0..3].copy_from_slice(&c_prev);
                g11[3] = -dot(b, ep.t);
                g11[4..7].copy_from_slice(&scale(add(c_prev, c_next), -1.0));
                g11[7] = dot(b, en.t);
                g11[8..11].copy_from_slice(&c_next);
                ws.band.add_rank1(4 * (i - 1), &g11, w);
            }
        }
    }
}

/// An edge thinner than this fraction of the nozzle radius counts as pinched off.
const BREAKUP_RADIUS_FRACTION: f64 = 0.02;

/// A vertex sticks when its height is at most this many radii: the thread lays down on the
/// plate asymptotically, so an exact z = a would leave lying vertices free indefinitely.
const STICK_TOLERANCE: f64 = 1.05;

/// Turning angle at b of the plane polyline a, b, c in rad; `None` at a repeated point.
pub(crate) fn turning_angle(a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> Option<f64> {
    let e0 = [b[0] - a[0], b[1] - a[1]];
    let e1 = [c[0] - b[0], c[1] - b[1]];
    let (l0, l1) = (e0[0].hypot(e0[1]), e1[0].hypot(e1[1]));
    if l0 <= 0.0 || l1 <= 0.0 {
        return None;
    }
    Some(
        ((e0[0] * e1[0] + e0[1] * e1[1]) / (l0 * l1))
            .clamp(-1.0, 1.0)
            .acos(),
    )
}

/// Allowed nozzle poses: above the plate by more than two nozzle radii, tilt below 80°.
fn check_pose(pose: &NozzlePose, a0: f64, _t: f64) -> Result<(), String> {
    let vals = [pose.x_m, pose.y_m, pose.z_m, pose.phi_rad, pose.theta_rad];
    if vals.iter().any(|v| !v.is_finite()) {
        return Err("non-finite pose".into());
    }
    if pose.z_m <= 2.0 * a0 {
        return Err(format!(
            "z_m = {} must be above 2 nozzle radii ({} m)",
            pose.z_m,
            2.0 * a0
        ));
    }
    if pose.theta_rad.abs() >= 80f64.to_radians() {
        return Err(format!(
            "|theta_rad| = {} must be below 80°",
            pose.theta_rad.abs()
        ));
    }
    Ok(())
}
