//! Physical and numerical parameters of a simulation: the fluid, the nozzle, gravity, the plate
//! (belt) velocity and the numerics, with the two named configurations (`ribe-2006`, the
//! default, and `seed-5pas`) and range validation that names the offending field.

use crate::SimError;

/// The fluid. Newtonian, incompressible.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct Fluid {
    /// Dynamic viscosity μ in Pa·s. Default 97 (Ribe 2006 reference silicone oil, ν = 1000 cm²/s).
    /// Sets the stretching (3μA), bending (3μI) and twisting (μJ) resistance: a higher value
    /// gives slower, larger-scale coiling.
    pub viscosity_pa_s: f64,
    /// Density ρ in kg/m³. Default 970. Sets weight and inertia.
    pub density_kg_m3: f64,
    /// Surface tension γ in N/m. Default 0.0215. Adds a contractile axial force πγa per edge
    /// (only when `SimParams::surface_tension` is true).
    pub surface_tension_n_m: f64,
}

/// The nozzle the fluid leaves from.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct NozzleParams {
    /// Inner radius a0 of the nozzle in m. Default 0.34e-3 (d = 0.68 mm, Ribe 2006).
    pub radius_m: f64,
    /// Volumetric flow rate Q in m³/s. Default 2.15e-9 (Ribe 2006). The extrusion speed is
    /// U0 = Q/(π a0²).
    pub flow_rate_m3_s: f64,
}

/// Numerical settings. Every field has a default; `None` means "chosen automatically".
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
#[cfg_attr(feature = "serde", serde(default, deny_unknown_fields))]
pub struct Numerics {
    /// Fixed time step in s. Default `None`: automatic, from the deformation rate of the thread
    /// (which contains the coil's angular rate): dt = `deformation_per_step` / max(|Δv|/ℓ),
    /// capped by `dt_max_s`. A fixed step is still halved when a step is rejected.
    pub dt_s: Option<f64>,
    /// Largest automatic time step in s. Default 1e-2 (measured at 5 cm with the default
    /// fluid: coil frequency within 1.5% of the dt = 1 ms value).
    pub dt_max_s: f64,
    /// Smallest time step in s. Default 1e-7. A step that is rejected at this size ends the run
    /// with `SimError::NoConvergence`.
    pub dt_min_s: f64,
    /// Largest relative deformation of any edge per step (dimensionless). Default 0.1: about
    /// 60 steps per turn of the fastest-turning edge (measured at 5 cm: frequency, radius and
    /// U_c within 2%, 2% and 4% of a reference at 0.05 with dt ≤ 2 ms). Steps deforming an edge by more than
    /// min(10 × this, 0.5) are rejected and retried at half the step.
    pub deformation_per_step: f64,
    /// Largest edge length in m away from the plate. Default `None` = 6·a0 (measured at 5 and 10 cm: 3·a0, 4·a0 and 6·a0 give the
    /// same coil within 0.5%; 9·a0 moves f by 2%). Longer free edges
    /// are split.
    pub max_edge_m: Option<f64>,
    /// Away from the plate, free edges longer than this many times their own radius are split,
    /// besides `max_edge_m`: the mesh follows the thread as it thins on its fall. Default 12:
    /// no effect where the thread is still thicker than half the nozzle's radius (the default
    /// fluid up to 5 cm with the nozzle still or moving at up to 2 cm/s runs bit for bit as
    /// without it; from 6.5 cm, or drawn at 5 cm/s, the thread is thinner). Measured: the
    /// default fluid 10 cm up without surface tension coils at 8.3 Hz with a fixed 6·a0 edge
    /// and folds at 6.6 Hz with 2× finer numerics; with this rule both runs fold, within 4%
    /// (BENCHMARKS.md, "Convergence").
    pub far_edge_radii: f64,
    /// Length in m of the edges emitted at the nozzle. Default `None` = 2·a0 (1 mm for the
    /// seed nozzle, as physics.md §4 proposes).
    pub emit_edge_m: Option<f64>,
    /// Near the plate (below `refine_height_m`), free edges longer than this many times their
    /// own radius are split. Default 0.7 (≈ coil radius / 7 for the default fluid at 5 cm).
    pub near_edge_radii: f64,
    /// Near the plate, edges may be as long as this turning angle (rad) times the local radius
    /// of curvature of the thread when that exceeds `near_edge_radii` × radius: wide coils and
    /// straight stretches are not over-resolved. Default 0.15 (≈ 40 edges per coil turn).
    pub max_turn_rad: f64,
    /// No edge is split below this length in m. Default `None` = 0.1·a0.
    pub min_edge_m: Option<f64>,
    /// Height in m below which the near-plate edge length applies (linear blend to `max_edge_m`
    /// over the next `refine_height_m`). Default `None` = max(3 mm, 0.06·nozzle height): the coil's
    /// bending boundary layer (measured: 3 mm and 6 mm give the same coil at 5 cm).
    pub refine_height_m: Option<f64>,
    /// Stuck vertices kept in the solve as the clamped lower end (K). Default 3. Older stuck
    /// vertices leave the solve and join the deposited curve, so the cost does not grow with
    /// the printed length.
    pub stuck_kept: usize,
    /// Step budget: at most this many steps per simulated second in one `advance` (plus 16).
    /// Default 2e5 (a mean step of 5 µs). Exceeding it ends the run with
    /// `SimError::NoConvergence`, so a thread whose automatic step collapses cannot hang the
    /// caller.
    pub max_steps_per_s: f64,
    /// Largest number of vertices in the solve. Default 4000. Exceeding it ends the run with
    /// `SimError::TooManyVertices` instead of slowing down without bound.
    pub max_vertices: usize,
    /// Number of linearisations per step. Default 1: the linearly implicit step
    /// (M + dt·D(xⁿ)) vⁿ⁺¹ = M vⁿ + dt·f. With 2 or more the viscous matrix is re-evaluated
    /// at the predicted end-of-step geometry (Picard iterations towards backward Euler). Kept
    /// for measurement only: at the automatic step 2 iterations are less accurate than 1 and
    /// 4 or more do not converge (the thread pinches off within seconds).
    pub iterations: usize,
    /// Implicitness of the surface-tension force in [0, 1]: the weight of its transverse
    /// stiffness (T/ℓ)(I − ttᵀ) in the step matrix. Default 0 (explicit): in the coil the
    /// capillary "string tension" πγa·κ dominates gravity, and the implicit term is an O(dt)
    /// bias (measured: coil frequency −9% at dt = 4 ms with 1, −1% with 0), while the explicit
    /// force is stable at the automatic step because viscous stretching dominates it
    /// (dt·γ/(3μa) ≪ 1).
    pub surface_tension_implicitness: f64,
    /// Lateral offset of the initial jet's lower end, in units of a0. Default 0.2. A tiny
    /// deterministic asymmetry so that the straight jet starts to coil.
    pub initial_offset_radii: f64,
    /// Lateral jitter of the nozzle, relative to the extrusion speed U0 (dimensionless). Each
    /// vertex released from the nozzle gets a random velocity perpendicular to the nozzle
    /// axis, uniform in a disc of radius this × U0. Default 0.05. A real nozzle is never
    /// perfectly still and round; without this seeded noise a thread started in an
    /// axisymmetric state can stay in a symmetric heap or fold in one plane where a real one
    /// coils (measured: with 0 or 0.01 the seed fluid at 2 cm, 2× finer numerics, settles into
    /// a heap; with 0.05 it coils like the default run). 0 turns it off.
    pub nozzle_jitter_rel: f64,
    /// Whether edges near the plate also resolve the bend of the deposit being laid (edges ≤
    /// `max_turn_rad` × the median radius of curvature of the last laid points), not only the
    /// falling thread's own bend. Default false. Turn it on where the deposit check refuses a
    /// run as under-resolved: a fast, tight coil under a thread that is still straight just
    /// above it (the seed fluid at 5 cm is laid 1 mm apart on a 0.8 mm coil without it). Off
    /// by default because with a moving nozzle it changes the print by more than it resolves
    /// (measured: follow-tangent on the sine preset at 5 cm, composite 9.0 mm without, 18.5 mm
    /// with, 14.2 mm and 12.4 mm with 2× finer numerics without and with it).
    pub resolve_deposit_bend: bool,
    /// Largest median turning angle per deposited point, in rad, over the last 64 points.
    /// Default 1.0 (about 6 points per coil turn; the validated coils of the reference oil lay
    /// up to 0.64 rad per point, at 4 mm). A deposit turning more per point is aliased: the
    /// run stops with `SimError::UnderResolved`, saying which numerics to refine. A large
    /// number turns the check off.
    pub max_deposit_turn_rad: f64,
    /// Highest nozzle height, in gravitational-viscous lengths ℓ = (ν²/g)^{1/3}, at which
    /// numerics coarser than [`INERTIAL_FINENESS`] times the defaults may run. Default 1.
    /// Above it inertia shapes the whole falling thread, and the default numerics settle into
    /// another coiling state than finer ones (measured: the default fluid 12.5 cm up, 1.24 ℓ,
    /// with surface tension, mean of 3 seeds: radius of gyration 2.13 mm by default and 1.82 mm
    /// at 2× before `far_edge_radii`, 1.86 and 1.93 mm at 4× and 8× with it), so such a run
    /// stops at once with `SimError::UnderResolved`
    /// naming the numerics to set. A large number turns the check off.
    pub inertial_height_lengths: f64,
    /// Seed of the nozzle jitter's random stream. Default 0. The same seed gives the same
    /// run, bit for bit.
    pub jitter_seed: u64,
}

/// How many times finer than the defaults, in every field that [`SimParams::refined`] divides,
/// the numerics must be to run above `numerics.inertial_height_lengths`: 4× and 8× agree within
/// 5% where 1× and 2× do not (BENCHMARKS.md, "Convergence").
pub const INERTIAL_FINENESS: f64 = 4.0;

impl Default for Numerics {
    fn default() -> Self {
        Self {
            dt_s: None,
            dt_max_s: 1e-2,
            dt_min_s: 1e-7,
            deformation_per_step: 0.1,
            max_edge_m: None,
            emit_edge_m: None,
            near_edge_radii: 0.7,
            far_edge_radii: 12.0,
            inertial_height_lengths: 1.0,
            max_turn_rad: 0.15,
            min_edge_m: None,
            refine_height_m: None,
            stuck_kept: 3,
            max_steps_per_s: 2e5,
            max_vertices: 4000,
            iterations: 1,
            surface_tension_implicitness: 0.0,
            initial_offset_radii: 0.2,
            nozzle_jitter_rel: 0.05,
            max_deposit_turn_rad: 1.0,
            resolve_deposit_bend: false,
            jitter_seed: 0,
        }
    }
}

/// Everything that defines a simulation except the nozzle's pose and motion.
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize, serde::Deserialize))]
pub struct SimParams {
    /// The fluid. Default: Ribe 2006 reference oil.
    pub fluid: Fluid,
    /// The nozzle. Default: d = 0.68 mm, Q = 2.15e-9 m³/s.
    pub nozzle: NozzleParams,
    /// Gravitational acceleration in m/s², acting along −z. Default 9.81.
    pub gravity_m_s2: f64,
    /// Whether surface tension acts. Default true.
    pub surface_tension: bool,
    /// Velocity of the plate (belt) in m/s, [vx, vy]. Default [0, 0] (still plate).
    pub substrate_velocity_m_s: [f64; 2],
    /// Numerical settings.
    pub numerics: Numerics,
}

impl Default for SimParams {
    fn default() -> Self {
        Self::ribe_2006()
    }
}

impl SimParams {
    /// The default configuration: the Ribe, Habibi & Bonn 2006 reference experiment
    /// (η = 97 Pa·s, ρ = 970 kg/m³, γ = 0.0215 N/m, d = 0.68 mm, Q = 2.15e-9 m³/s).
    pub fn ribe_2006() -> Self {
        Self {
            fluid: Fluid {
                viscosity_pa_s: 97.0,
                density_kg_m3: 970.0,
                surface_tension_n_m: 0.0215,
            },
            nozzle: NozzleParams {
                radius_m: 0.34e-3,
                flow_rate_m3_s: 2.15e-9,
            },
            gravity_m_s2: 9.81,
            surface_tension: true,
            substrate_velocity_m_s: [0.0, 0.0],
            numerics: Numerics::default(),
        }
    }

    /// The seed paper's viscosity: η = 5 Pa·s, a0 = 0.5 mm, Q = 1e-8 m³/s (physics.md §4).
    /// The hard case: thin, fast coils at the plate.
    pub fn seed_5pas() -> Self {
        let mut p = Self::ribe_2006();
        p.fluid.viscosity_pa_s = 5.0;
        p.nozzle.radius_m = 0.5e-3;
        p.nozzle.flow_rate_m3_s = 1e-8;
        p
    }

    /// A named configuration: `"ribe-2006"` or `"seed-5pas"`.
    pub fn named(name: &str) -> Option<Self> {
        match name {
            "ribe-2006" => Some(Self::ribe_2006()),
            "seed-5pas" => Some(Self::seed_5pas()),
            _ => None,
        }
    }

    /// Extrusion speed U0 = Q/(π a0²) in m/s.
    pub fn extrusion_speed_m_s(&self) -> f64 {
        self.nozzle.flow_rate_m3_s / (std::f64::consts::PI * self.nozzle.radius_m.powi(2))
    }

    /// Length of an emitted edge in m.
    pub fn emit_edge_m(&self) -> f64 {
        self.numerics
            .emit_edge_m
            .unwrap_or(2.0 * self.nozzle.radius_m)
    }

    /// Largest edge length away from the plate in m.
    pub fn max_edge_m(&self) -> f64 {
        self.numerics
            .max_edge_m
            .unwrap_or(6.0 * self.nozzle.radius_m)
    }

    /// Shortest edge that may still be split, in m.
    pub fn min_edge_m(&self) -> f64 {
        self.numerics
            .min_edge_m
            .unwrap_or(0.1 * self.nozzle.radius_m)
    }

    /// The same run with numerics `factor` times finer in mesh and time: every edge length
    /// (emitted, longest, near-plate in radii, turning angle per edge, shortest), the
    /// deformation per step and the largest step divided by `factor`; a fixed `dt_s` too. The
    /// step budget and vertex cap grow with it; the deposit check's limit stays (it is a
    /// safety net, not a resolution). A convergence study compares a run with
    /// `refined(2.0)` of itself.
    pub fn refined(&self, factor: f64) -> SimParams {
        let mut p = *self;
        let n = &mut p.numerics;
        n.emit_edge_m = Some(self.emit_edge_m() / factor);
        n.max_edge_m = Some(self.max_edge_m() / factor);
        n.min_edge_m = Some(self.min_edge_m() / factor);
        n.near_edge_radii /= factor;
        n.far_edge_radii /= factor;
        n.max_turn_rad /= factor;
        n.deformation_per_step /= factor;
        n.dt_max_s /= factor;
        n.dt_s = n.dt_s.map(|dt| dt / factor);
        n.max_steps_per_s *= factor;
        n.max_vertices = (n.max_vertices as f64 * factor).ceil() as usize;
        p
    }

    /// The gravitational-viscous length (ν²/g)^{1/3} in m: the height scale of the coiling
    /// regimes (Ribe 2004). Below about one of it the thread's fall is viscous and
    /// gravitational; above it inertia matters along the whole thread.
    pub fn viscous_gravity_length_m(&self) -> f64 {
        let nu = self.fluid.viscosity_pa_s / self.fluid.density_kg_m3;
        (nu * nu / self.gravity_m_s2.max(1e-9)).cbrt()
    }

    /// How many times finer than the defaults these numerics are: the smallest ratio, over
    /// the fields [`SimParams::refined`] divides (emitted, longest and far edges, near-plate
    /// edges in radii, turning angle per edge, deformation per step, largest step), of the
    /// default value to this one. 1 for the defaults, 4 after `refined(4.0)`.
    pub fn fineness(&self) -> f64 {
        let d = Numerics::default();
        let n = &self.numerics;
        let a0 = self.nozzle.radius_m;
        let ratio = |default: f64, value: f64| {
            if value > 0.0 {
                default / value
            } else {
                f64::INFINITY
            }
        };
        [
            ratio(6.0 * a0, self.max_edge_m()),
            ratio(2.0 * a0, self.emit_edge_m()),
            ratio(d.far_edge_radii, n.far_edge_radii),
            ratio(d.near_edge_radii, n.near_edge_radii),
            ratio(d.max_turn_rad, n.max_turn_rad),
            ratio(d.deformation_per_step, n.deformation_per_step),
            ratio(d.dt_max_s, n.dt_max_s),
        ]
        .into_iter()
        .fold(f64::INFINITY, f64::min)
    }

    /// Whether these numerics may run a nozzle `height_m` up at time `t_s`: above
    /// `numerics.inertial_height_lengths` gravitational-viscous lengths they must be
    /// [`INERTIAL_FINENESS`] times finer than the defaults, else `SimError::UnderResolved`
    /// says which fields to set, and to what.
    pub fn check_height_resolved(&self, height_m: f64, t_s: f64) -> Result<(), SimError> {
        let length = self.viscous_gravity_length_m();
        let lengths = height_m / length;
        // A hair of slack: `refined(4.0)` of the defaults must pass despite rounding.
        if lengths <= self.numerics.inertial_height_lengths
            || self.fineness() >= INERTIAL_FINENESS * (1.0 - 1e-9)
        {
            return Ok(());
        }
        let n = &self.numerics;
        let d = Numerics::default();
        let a0 = self.nozzle.radius_m;
        let f = INERTIAL_FINENESS;
        Err(SimError::UnderResolved {
            t_s,
            reason: format!(
                "the nozzle is {:.2} cm up, {lengths:.2} gravitational-viscous lengths ((ν²/g)^(1/3) = {:.2} cm), above numerics.inertial_height_lengths = {}: there inertia shapes the whole falling thread and numerics coarser than {f}x the defaults settle into another coiling state than finer ones (their deposit is not converged)",
                height_m * 100.0,
                length * 100.0,
                n.inertial_height_lengths,
            ),
            refine: format!(
                "numerics, each at most 1/{f} of its default as SimParams::refined({f:.1}) sets them: numerics.deformation_per_step <= {:e} (now {:e}), numerics.max_edge_m <= {:e} (now {:e}), numerics.emit_edge_m <= {:e} (now {:e}), numerics.far_edge_radii <= {} (now {}), numerics.near_edge_radii <= {} (now {}), numerics.max_turn_rad <= {} (now {}), numerics.dt_max_s <= {:e} (now {:e}); a run then takes about {:.0}x as long; or raise numerics.inertial_height_lengths above {lengths:.2} to run unconverged",
                d.deformation_per_step / f,
                n.deformation_per_step,
                6.0 * a0 / f,
                self.max_edge_m(),
                2.0 * a0 / f,
                self.emit_edge_m(),
                d.far_edge_radii / f,
                n.far_edge_radii,
                d.near_edge_radii / f,
                n.near_edge_radii,
                d.max_turn_rad / f,
                n.max_turn_rad,
                d.dt_max_s / f,
                n.dt_max_s,
                f * f,
            ),
        })
    }

    /// Check every field's range; the error names the field.
    pub fn validate(&self) -> Result<(), SimError> {
        fn positive(field: &str, v: f64) -> Result<(), SimError> {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(SimError::invalid(
                    field,
                    format!("must be finite and > 0, got {v}"),
                ))
            }
        }
        fn non_negative(field: &str, v: f64) -> Result<(), SimError> {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(SimError::invalid(
                    field,
                    format!("must be finite and >= 0, got {v}"),
                ))
            }
        }
        positive("fluid.viscosity_pa_s", self.fluid.viscosity_pa_s)?;
        positive("fluid.density_kg_m3", self.fluid.density_kg_m3)?;
        non_negative("fluid.surface_tension_n_m", self.fluid.surface_tension_n_m)?;
        positive("nozzle.radius_m", self.nozzle.radius_m)?;
        if self.nozzle.radius_m > 0.05 {
            return Err(SimError::invalid(
                "nozzle.radius_m",
                format!(
                    "must be <= 0.05 m (a thin thread), got {}",
                    self.nozzle.radius_m
                ),
            ));
        }
        positive("nozzle.flow_rate_m3_s", self.nozzle.flow_rate_m3_s)?;
        non_negative("gravity_m_s2", self.gravity_m_s2)?;
        for (i, v) in self.substrate_velocity_m_s.iter().enumerate() {
            if !v.is_finite() || v.abs() > 10.0 {
                return Err(SimError::invalid(
                    &format!("substrate_velocity_m_s[{i}]"),
                    format!("must be finite with |v| <= 10 m/s, got {v}"),
                ));
            }
        }
        let n = &self.numerics;
        if let Some(dt) = n.dt_s {
            positive("numerics.dt_s", dt)?;
            if dt < n.dt_min_s {
                return Err(SimError::invalid(
                    "numerics.dt_s",
                    format!("must be >= numerics.dt_min_s = {}, got {dt}", n.dt_min_s),
                ));
            }
        }
        positive("numerics.dt_max_s", n.dt_max_s)?;
        positive("numerics.dt_min_s", n.dt_min_s)?;
        if n.dt_min_s > n.dt_max_s {
            return Err(SimError::invalid(
                "numerics.dt_min_s",
                format!(
                    "must be <= numerics.dt_max_s = {}, got {}",
                    n.dt_max_s, n.dt_min_s
                ),
            ));
        }
        positive("numerics.deformation_per_step", n.deformation_per_step)?;
        if n.deformation_per_step > 0.5 {
            return Err(SimError::invalid(
                "numerics.deformation_per_step",
                format!("must be <= 0.5, got {}", n.deformation_per_step),
            ));
        }
        if let Some(v) = n.max_edge_m {
            positive("numerics.max_edge_m", v)?;
        }
        if let Some(v) = n.emit_edge_m {
            positive("numerics.emit_edge_m", v)?;
        }
        if let Some(v) = n.min_edge_m {
            positive("numerics.min_edge_m", v)?;
        }
        if let Some(v) = n.refine_height_m {
            non_negative("numerics.refine_height_m", v)?;
        }
        positive("numerics.near_edge_radii", n.near_edge_radii)?;
        positive("numerics.far_edge_radii", n.far_edge_radii)?;
        non_negative(
            "numerics.inertial_height_lengths",
            n.inertial_height_lengths,
        )?;
        non_negative("numerics.max_turn_rad", n.max_turn_rad)?;
        if self.min_edge_m() * 2.5 > self.max_edge_m() {
            return Err(SimError::invalid(
                "numerics.min_edge_m",
                format!(
                    "must be <= numerics.max_edge_m / 2.5 = {}, got {}",
                    self.max_edge_m() / 2.5,
                    self.min_edge_m()
                ),
            ));
        }
        if self.emit_edge_m() > self.max_edge_m() {
            return Err(SimError::invalid(
                "numerics.emit_edge_m",
                format!(
                    "must be <= numerics.max_edge_m = {}, got {}",
                    self.max_edge_m(),
                    self.emit_edge_m()
                ),
            ));
        }
        if n.stuck_kept < 2 {
            return Err(SimError::invalid(
                "numerics.stuck_kept",
                format!("must be >= 2, got {}", n.stuck_kept),
            ));
        }
        positive("numerics.max_steps_per_s", n.max_steps_per_s)?;
        if n.max_vertices < 8 {
            return Err(SimError::invalid(
                "numerics.max_vertices",
                format!("must be >= 8, got {}", n.max_vertices),
            ));
        }
        if n.iterations == 0 || n.iterations > 10 {
            return Err(SimError::invalid(
                "numerics.iterations",
                format!("must be in 1..=10, got {}", n.iterations),
            ));
        }
        let sti = n.surface_tension_implicitness;
        if !(sti.is_finite() && (0.0..=1.0).contains(&sti)) {
            return Err(SimError::invalid(
                "numerics.surface_tension_implicitness",
                format!("must be in [0, 1], got {sti}"),
            ));
        }
        non_negative("numerics.initial_offset_radii", n.initial_offset_radii)?;
        non_negative("numerics.nozzle_jitter_rel", n.nozzle_jitter_rel)?;
        if n.max_deposit_turn_rad.is_nan() || n.max_deposit_turn_rad <= 0.0 {
            return Err(SimError::invalid(
                "numerics.max_deposit_turn_rad",
                format!("must be > 0, got {}", n.max_deposit_turn_rad),
            ));
        }
        if n.nozzle_jitter_rel > 1.0 {
            return Err(SimError::invalid(
                "numerics.nozzle_jitter_rel",
                format!("must be <= 1, got {}", n.nozzle_jitter_rel),
            ));
        }
        Ok(())
    }
}
