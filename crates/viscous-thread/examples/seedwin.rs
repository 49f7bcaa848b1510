//! Development probe: windowed coil measurements for a run.
use viscous_thread::{NozzlePose, SimParams, Simulation, analysis};
fn main() {
    let a: Vec<String> = std::env::args().collect();
    let h: f64 = a[1].parse().unwrap();
    let dur: f64 = a[2].parse().unwrap();
    let win: f64 = a[3].parse().unwrap();
    let mut sim =
        Simulation::new(SimParams::named(&a[4]).unwrap(), NozzlePose::at_height(h)).unwrap();
    let r = sim.advance([0.0; 5], dur);
    println!("{r:?}");
    let dep = sim.deposited();
    let mut t = win;
    while t <= sim.time_s() {
        let pts: Vec<_> = dep
            .iter()
            .filter(|p| p.t_s >= t - win && p.t_s < t)
            .copied()
            .collect();
        if let Some(m) = analysis::measure_coil(&pts, 0.0) {
            println!(
                "t={t:.3} n={} f={:.1} R={:.3}mm res={:.3} Uc={:.1}cm/s",
                m.points,
                m.frequency_hz,
                m.radius_m * 1e3,
                m.residual_rel,
                m.laying_speed_m_s * 100.0
            );
        }
        t += win;
    }
}
