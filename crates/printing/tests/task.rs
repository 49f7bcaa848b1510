//! The printing environment over the real simulator: stabilisation, target placement, reward,
//! termination, observations, configuration errors, and the baselines.

use printing::Environment;
use printing::EpisodeEnd;
use printing::{Dof, EnvConfig, Observation, PrintingEnv, PrintingError};

fn line(length_m: f64) -> EnvConfig {
    EnvConfig::straight_line(length_m, 0.05).unwrap()
}

#[test]
fn stabilisation_is_straight_and_the_target_starts_at_the_contact_tangent_to_the_lead_in() {
    let mut cfg = line(0.02);
    // a target leaving at 90°: it must be rotated to leave along +x
    cfg.target = pattern::Polyline::new(vec![[1.0, 1.0], [1.0, 1.01], [1.005, 1.02]]).unwrap();
    let env = PrintingEnv::new(cfg).unwrap();
    let lead = env.lead_in();
    assert!(lead.straight, "{lead:?}");
    // laying speed of the default fluid at 7 cm: physics.md §4.2 measured 2.72 cm/s; allow ±30%
    assert!((0.019..0.036).contains(&lead.laying_speed_m_s), "{lead:?}");
    assert!((lead.lead_in_speed_m_s / lead.laying_speed_m_s - 1.2).abs() < 1e-12);
    // the nozzle leads the contact along +x
    assert!(
        lead.lag_m[0] > 0.0 && lead.lag_m[1].abs() < 0.1 * lead.lag_m[0],
        "{lead:?}"
    );
    let contact = env.simulation().contact().unwrap();
    let start = env.target().point_at_m(0.0);
    assert!((start[0] - contact.x_m).abs() < 1e-12 && (start[1] - contact.y_m).abs() < 1e-12);
    let tangent = env.target().tangent_at_m(0.0);
    assert!(
        (tangent[0] - 1.0).abs() < 1e-9 && tangent[1].abs() < 1e-9,
        "{tangent:?}"
    );
    assert!((env.target().length_m() - (0.01 + 0.005f64.hypot(0.01))).abs() < 1e-12);
    // The recorded stabilisation replays to the snapshot: held still, then v0 along +x from
    // motion_start_s to the snapshot (what the G-code repeats before the learned path).
    let nozzle = env.simulation().nozzle();
    let [x, y, z] = lead.still_nozzle_m;
    assert!(
        0.0 < lead.motion_start_s && lead.motion_start_s < lead.snapshot_time_s,
        "{lead:?}"
    );
    let travelled = lead.lead_in_speed_m_s * (lead.snapshot_time_s - lead.motion_start_s);
    assert!(
        (nozzle.x_m - (x + travelled)).abs() < 1e-9,
        "{nozzle:?} vs {lead:?}"
    );
    assert!((nozzle.y_m - y).abs() < 1e-12 && (nozzle.z_m - z).abs() < 1e-12);
}

#[test]
fn rewards_sum_to_minus_the_deviation_integral_and_the_episode_is_truncated_at_the_target_length() {
    let mut env = PrintingEnv::new(line(0.015)).unwrap();
    env.reset().unwrap();
    let mut total = 0.0;
    let end = loop {
        // a wobbling nozzle
        let k = env.printed().len() as f64;
        let step = env.step(&[0.02, 0.01 * (k * 0.3).sin()]).unwrap();
        total += step.reward;
        assert!(step.reward <= 0.0);
        if let Some(end) = step.end {
            break end;
        }
    };
    assert_eq!(end, EpisodeEnd::Truncated);
    let target = env.target().clone();
    assert!(env.printed_length_m() >= target.length_m());
    let printed = pattern::Polyline::new(env.printed().to_vec()).unwrap();
    let whole = pattern::metrics::deviation_integral(&target, &printed, 0.0, target.length_m());
    assert!((total + whole).abs() <= 1e-9 * whole, "{total} vs {whole}");
    assert!(whole > 0.0);
}

#[test]
fn an_invalid_height_terminates_with_the_strong_negative_reward() {
    let mut cfg = line(0.02);
    cfg.dof = vec![Dof::Vx, Dof::Vz];
    cfg.min_height_m = 0.0688;
    let mut env = PrintingEnv::new(cfg).unwrap();
    env.reset().unwrap();
    let mut steps = 0;
    let step = loop {
        steps += 1;
        let step = env.step(&[0.03, -0.05]).unwrap();
        if step.end.is_some() {
            break step;
        }
    };
    // 0.5 mm per period at 5 cm/s: z = 0.0695, 0.069, then 0.0685 < 0.0688
    assert_eq!(steps, 3);
    assert_eq!(step.end, Some(EpisodeEnd::Terminal));
    // −L² with L the placed target length (0.02 m up to the rounding of its placement)
    let length = env.target().length_m();
    assert_eq!(step.reward, -length * length);
    assert!((length - 0.02).abs() < 1e-12);
}

#[test]
fn observation_dimensions_and_contents() {
    let mut cfg = line(0.02);
    cfg.dof = vec![Dof::Vx, Dof::Vy, Dof::Vz];
    let mut env = PrintingEnv::new(cfg.clone()).unwrap();
    assert_eq!(env.obs_dim(), 7);
    let obs = env.reset().unwrap();
    assert_eq!(obs.len(), 7);
    assert_eq!(obs[0], 0.0, "nothing printed yet");
    assert_eq!(
        &obs[1..3],
        &[0.0, 0.0],
        "positions relative to the snapshot"
    );
    assert!((obs[3] - 0.07).abs() < 1e-12, "height");
    let mut step = env.step(&[0.01, -0.02, 0.0]).unwrap();
    assert_eq!(&step.obs[4..7], &[0.01, -0.02, 0.0], "last action");
    assert!((step.obs[1] - 1e-4).abs() < 1e-12 && (step.obs[2] + 2e-4).abs() < 1e-12);
    for _ in 0..10 {
        step = env.step(&[0.03, 0.0, 0.0]).unwrap();
    }
    assert!(step.obs[0] > 0.0 && step.obs[0] == env.printed_length_m());

    cfg.observation = Observation::Rich;
    let mut env = PrintingEnv::new(cfg).unwrap();
    assert_eq!(env.obs_dim(), 7 + 2 * 4 + 4);
    let obs = env.reset().unwrap();
    // first look-ahead point: 2 mm ahead of the contact along +x
    assert!(
        (obs[7] - 2e-3).abs() < 1e-9 && obs[8].abs() < 1e-9,
        "{obs:?}"
    );
    // lag: nozzle minus contact
    let lag = env.lead_in().lag_m;
    assert!((obs[17] - lag[0]).abs() < 1e-12 && (obs[18] - lag[1]).abs() < 1e-12);
    // all 5 DOFs: the paper's 11
    let mut cfg = line(0.02);
    cfg.dof = vec![Dof::Vx, Dof::Vy, Dof::Vz, Dof::Vphi, Dof::Vtheta];
    cfg.lead_in_speed_m_s = Some(0.035);
    assert_eq!(PrintingEnv::new(cfg).unwrap().obs_dim(), 11);
}

#[test]
fn bad_configurations_name_the_field() {
    let field = |cfg: EnvConfig| match PrintingEnv::new(cfg) {
        Err(PrintingError::InvalidConfig { field, .. }) => field,
        Err(e) => panic!("unexpected {e}"),
        Ok(_) => panic!("accepted"),
    };
    let mut c = line(0.02);
    c.height_m = 0.2;
    assert_eq!(field(c), "env.height_m");
    let mut c = line(0.02);
    c.dof = vec![];
    assert_eq!(field(c), "env.dof");
    let mut c = line(0.02);
    c.dof = vec![Dof::Vx, Dof::Vx];
    assert_eq!(field(c), "env.dof");
    let mut c = line(0.02);
    c.control_period_s = 0.0;
    assert_eq!(field(c), "env.control_period_s");
    let mut c = line(0.02);
    c.max_speed_m_s = f64::NAN;
    assert_eq!(field(c), "env.max_speed_m_s");
}

#[test]
fn follow_lagged_prints_the_line_far_better_than_follow() {
    let mut env = PrintingEnv::new(line(0.03)).unwrap();
    let follow = printing::baselines::run(&mut env, printing::baselines::Baseline::Follow, 0.005);
    let follow_time = env.episode_time_s();
    let lagged =
        printing::baselines::run(&mut env, printing::baselines::Baseline::FollowLagged, 0.005);
    // follow at 0.5 cm/s against a ~2.8 cm/s laying speed coils; the lagged one runs straight
    assert!(lagged > 10.0 * follow, "{lagged} vs {follow}");
    assert!(env.episode_time_s() < follow_time);
    // the nozzle path is recorded every control period
    let rec = env.recording().unwrap();
    assert!(rec.nozzle.len() > 10);
    let dt = rec.nozzle[1][0] - rec.nozzle[0][0];
    assert!((dt - 0.01).abs() < 1e-9);
}
