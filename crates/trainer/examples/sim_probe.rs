//! Probe: simulator cost and laying speed at 7 cm (development aid).
use viscous_thread::{NozzlePose, SimParams, Simulation};
fn main() {
    let h: f64 = std::env::args()
        .nth(1)
        .map(|s| s.parse().unwrap())
        .unwrap_or(0.07);
    let mut sim = Simulation::new(SimParams::ribe_2006(), NozzlePose::at_height(h)).unwrap();
    let t0 = std::time::Instant::now();
    let mut last_len = 0.0;
    for k in 0..60 {
        sim.advance([0.0; 5], 0.1).unwrap();
        let d = sim.deposited();
        let len: f64 = d
            .windows(2)
            .map(|w| (w[1].x_m - w[0].x_m).hypot(w[1].y_m - w[0].y_m))
            .sum();
        if k % 5 == 4 {
            println!(
                "t {:.1} s wall {:.2} s deposited {} arc {:.4} m rate {:.4} m/s contact {:?}",
                sim.time_s(),
                t0.elapsed().as_secs_f64(),
                d.len(),
                len,
                (len - last_len) / 0.5,
                sim.contact()
            );
            last_len = len;
        }
    }
    let m = viscous_thread::analysis::measure_coil(&sim.deposited(), sim.time_s() - 1.5);
    println!("{m:?}");
    let t1 = std::time::Instant::now();
    for _ in 0..30 {
        sim.advance([0.04, 0.0, 0.0, 0.0, 0.0], 0.1).unwrap();
    }
    println!(
        "moving 3 s: wall {:.2}, stats {:?}",
        t1.elapsed().as_secs_f64(),
        sim.stats()
    );
    let d = sim.deposited();
    println!(
        "spread last 1s {:?}",
        viscous_thread::analysis::trace_spread_m(&d, sim.time_s() - 1.0)
    );
}
