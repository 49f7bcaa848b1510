// The job-spec settings the New-job form offers: each with its spec field (SI), the unit it is
// shown in, and its default. The form shows the default and sends what it shows, so the spec
// always says exactly what the user saw. The values are crates/jobs/src/spec.rs's defaults
// (ribe-2006 is the product's default fluid and nozzle, physics.md §4.1).

/** Fluid and nozzle defaults per named configuration (SI). */
export const CONFIGURATIONS = {
  'ribe-2006': {
    label: 'Ribe 2006 reference oil (97 Pa·s)',
    values: {
      'fluid.viscosity_pa_s': 97,
      'fluid.density_kg_m3': 970,
      'fluid.surface_tension_n_m': 0.0215,
      'nozzle.radius_m': 0.00034,
      'nozzle.flow_rate_m3_s': 2.15e-9,
    },
  },
  'seed-5pas': {
    label: 'Seed paper fluid (5 Pa·s)',
    values: {
      'fluid.viscosity_pa_s': 5,
      'fluid.density_kg_m3': 970,
      'fluid.surface_tension_n_m': 0.0215,
      'nozzle.radius_m': 0.0005,
      'nozzle.flow_rate_m3_s': 1e-8,
    },
  },
};

/**
 * Number fields: [field, label, unit, default (SI) or null for "server default", {min, step}, help].
 * A null default leaves the input empty and the field out of the spec.
 */
export const SECTIONS = [
  {
    id: 'fluid',
    title: 'Fluid',
    fields: [
      ['fluid.viscosity_pa_s', 'Viscosity', 'pa_s', 97, { min: 0, step: 'any' }, 'Dynamic viscosity η.'],
      ['fluid.density_kg_m3', 'Density', 'kg_m3', 970, { min: 0, step: 'any' }, ''],
      ['fluid.surface_tension_n_m', 'Surface tension', 'mn_m', 0.0215, { min: 0, step: 'any' }, ''],
    ],
  },
  {
    id: 'nozzle',
    title: 'Nozzle',
    fields: [
      ['nozzle.radius_m', 'Nozzle radius', 'mm', 0.00034, { min: 0, step: 'any' }, 'Inner radius of the orifice.'],
      ['nozzle.flow_rate_m3_s', 'Flow rate', 'ml_min', 2.15e-9, { min: 0, step: 'any' }, 'Volume extruded per minute.'],
      ['nozzle.height_m', 'Height', 'cm', 0.05, { min: 0, step: 'any' }, 'Nozzle height above the plate at the start.'],
      ['nozzle.min_height_m', 'Lowest height', 'cm', 0.01, { min: 0, step: 'any' }, 'The policy may not go lower.'],
      ['nozzle.max_height_m', 'Highest height', 'cm', 0.125, { min: 0, step: 'any' }, 'The policy may not go higher.'],
      ['nozzle.max_speed_m_s', 'Top speed', 'cm_s', 0.05, { min: 0, step: 'any' }, 'Bound on each linear velocity component.'],
    ],
  },
  {
    id: 'training',
    title: 'Training',
    fields: [
      ['training.episodes', 'Episodes', 'none', 300, { min: 1, step: 1 }, 'V-RACER budget: two-second windows and whole prints, after refine.'],
      ['training.seed', 'Seed', 'none', 0, { min: 0, step: 1 }, 'Same seed, same result.'],
    ],
  },
];

/** Advanced training settings: empty means "the server's default". */
export const ADVANCED = [
  ['training.follow_speed_m_s', 'Baseline follow speed', 'cm_s', 0.005, { min: 0, step: 'any' }, 'Speed of the follow-the-target baseline.'],
  ['nozzle.control_period_s', 'Control period', 's', 0.01, { min: 0, step: 'any' }, 'Time between two actions.'],
  ['nozzle.max_angular_speed_rad_s', 'Top tilt rate', 'rad_s', 1, { min: 0, step: 'any' }, 'Bound on φ and θ rates.'],
  ['training.eval_every', 'Evaluate every', 'none', 10, { min: 1, step: 1 }, 'Episodes between deterministic evaluations.'],
  ['training.learning_rate', 'Learning rate', 'none', 1e-4, { min: 0, step: 'any' }, ''],
  ['training.batch_size', 'Batch size', 'none', 256, { min: 1, step: 1 }, ''],
  ['training.gamma', 'Discount γ', 'none', 0.98, { min: 0, max: 1, step: 'any' }, 'Per decision; empty: 0.98 (residual) or 0.995 (absolute).'],
  ['training.refine_generations', 'CMA-ES generations', 'none', 40, { min: 0, step: 1 }, 'Refine\'s search budget.'],
];

/** Spec fields that hold whole numbers. */
export const INTEGER_FIELDS = new Set(['training.episodes', 'training.seed', 'training.batch_size', 'training.eval_every', 'training.refine_generations']);

export const DOFS = [
  ['vx', 'x velocity'],
  ['vy', 'y velocity'],
  ['vz', 'height velocity'],
  ['vphi', 'tilt φ rate'],
  ['vtheta', 'tilt θ rate'],
];
export const DEFAULT_DOF = ['vx', 'vy'];

export const CHOICES = [
  // refine: ILC then CMA-ES over the nozzle path (no network); vracer: the learned policy.
  ['training.algorithm', 'Algorithm', [['vracer', 'V-RACER'], ['refine', 'refine']], 'vracer', 'refine: ILC then CMA-ES over the path, no network.'],
  // residual: the policy moves the base controller's reference point; absolute: the paper's velocities.
  ['training.action', 'Action', [['residual', 'residual'], ['absolute', 'absolute (paper)']], 'residual', 'Residual: moves the base controller\'s reference point.'],
  ['training.base', 'Residual base', [['refine', 'refine plan'], ['follow-tangent', 'follow-tangent']], 'refine', 'What the residual moves.'],
  ['training.network', 'Network', [['mlp', 'MLP'], ['lstm', 'LSTM']], 'mlp'],
  // contact: target ahead in the frame of the laid trace (residual only); paper: arc length
  // printed, nozzle pose and last action (the seed paper's state).
  ['training.observation', 'Observation', [['', 'default'], ['contact', 'contact frame'], ['paper', 'paper'], ['rich', 'rich']], ''],
];

/** Set a dotted path in a nested object: set(o, 'a.b', 1) -> o.a.b = 1. */
export function setPath(obj, path, value) {
  const keys = path.split('.');
  let o = obj;
  for (const k of keys.slice(0, -1)) o = o[k] ??= {};
  o[keys[keys.length - 1]] = value;
}
