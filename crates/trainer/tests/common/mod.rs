//! Targets shared by the trainer's integration tests.

use trainer::{EnvConfig, Observation};

/// A quarter circle of radius 1 cm after 5 mm of straight line, printed from `height_m`: short
/// and curved. At 5 cm the thread lags a few millimetres; at 8 cm about 12 mm, more than the
/// bend's radius.
pub fn quarter_bend(height_m: f64, observation: Observation) -> EnvConfig {
    let mut points = vec![[0.0, 0.0]];
    for i in 0..=40 {
        let a = std::f64::consts::FRAC_PI_2 * i as f64 / 40.0;
        points.push([0.005 + 0.01 * a.sin(), 0.01 * (1.0 - a.cos())]);
    }
    let target = pattern::Polyline::new(points).unwrap();
    let mut cfg = EnvConfig::straight_line(target.length_m(), 0.05).unwrap();
    cfg.target = target;
    cfg.height_m = height_m;
    cfg.min_height_m = 0.01;
    cfg.max_height_m = 0.125;
    cfg.max_steps = 2000;
    cfg.observation = observation;
    cfg
}
