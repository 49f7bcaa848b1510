//! Development probe: watch the thinnest edge and the fastest vertex over time.
use viscous_thread::{NozzlePose, SimParams, Simulation, VertexKind};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let h: f64 = args[1].parse().unwrap();
    let dur: f64 = args[2].parse().unwrap();
    let mut p = SimParams::named(&args[3]).unwrap();
    let env = |k: &str| std::env::var(k).ok().map(|v| v.parse::<f64>().unwrap());
    if let Some(v) = env("STK") {
        p.numerics.surface_tension_implicitness = v;
    }
    if let Some(v) = env("DT") {
        p.numerics.dt_s = Some(v);
    }
    if let Some(v) = env("NEAR") {
        p.numerics.near_edge_radii = v;
    }
    if let Some(v) = env("MAXE") {
        p.numerics.max_edge_m = Some(v);
    }
    if let Some(v) = env("GAMMA") {
        p.fluid.surface_tension_n_m = v;
    }
    let step: f64 = env("EVERY").unwrap_or(0.05);
    let mut sim = Simulation::new(p, NozzlePose::at_height(h)).unwrap();
    while sim.time_s() < dur {
        if let Err(e) = sim.advance([0.0; 5], step) {
            println!("{e}");
            break;
        }
        let vs = sim.vertices();
        let (mut amin, mut zmin, mut vmax, mut zv) = (1.0f64, 0.0, 0.0f64, 0.0);
        for v in &vs {
            if matches!(v.kind, VertexKind::Free) {
                if v.radius_m < amin {
                    amin = v.radius_m;
                    zmin = v.x_m[2];
                }
                let s = (v.v_m_s[0].powi(2) + v.v_m_s[1].powi(2) + v.v_m_s[2].powi(2)).sqrt();
                if s > vmax {
                    vmax = s;
                    zv = v.x_m[2];
                }
            }
        }
        if std::env::var("PROFILE").is_ok() && sim.time_s() > env("PROFILE").unwrap() {
            for (i, v) in vs.iter().enumerate().filter(|(i, _)| i % 3 == 0) {
                println!(
                    "  {i} z={:.2}mm a={:.4}mm vz={:.3} kind={:?}",
                    v.x_m[2] * 1e3,
                    v.radius_m * 1e3,
                    v.v_m_s[2],
                    v.kind
                );
            }
            break;
        }
        let st = sim.stats();
        println!(
            "t={:.2} n={} dt={:.1e} amin={:.4}mm at z={:.2}mm vmax={:.3} at z={:.2}mm dep={}",
            sim.time_s(),
            vs.len(),
            st.last_dt_s,
            amin * 1e3,
            zmin * 1e3,
            vmax,
            zv * 1e3,
            sim.deposited_len()
        );
    }
}
