//! Development probe: run a still nozzle and print the coil measurement every second.
//!
//! `cargo run --release -p viscous-thread --example probe -- H_M DURATION_S [CONFIG [VISCOSITY]]`
//! prints `t, vertices, dt, rejected steps, deposited points, (f Hz, R mm, a1 mm, U_c cm/s,
//! circle residual, ΩRπa1²/Q)` over the last WIN s (default 3). Numerics overrides by
//! environment: REFINE, NEAR, MAXE, EMIT, DTMAX, DEF, ITER, DT, TURN, STK, GAMMA, BELT, NOST
//! (surface tension off), JIT, JSEED (nozzle jitter), FINE=F (all numerics F times finer, last), RDB (resolve_deposit_bend), CHUNK (s per advance call, default 0.1); DUMP/ALL/SKIP print vertices, DEPOSIT=FILE writes `x y t` per deposited point, EDGES prints the upper edges.
use viscous_thread::{NozzlePose, SimParams, Simulation, analysis};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let h: f64 = args.get(1).map(|s| s.parse().unwrap()).unwrap_or(0.05);
    let dur: f64 = args.get(2).map(|s| s.parse().unwrap()).unwrap_or(10.0);
    let cfg = args.get(3).cloned().unwrap_or("ribe-2006".into());
    let mut p = SimParams::named(&cfg).unwrap();
    if let Some(v) = args.get(4) {
        p.fluid.viscosity_pa_s = v.parse().unwrap();
    }
    let env = |k: &str| std::env::var(k).ok().map(|v| v.parse::<f64>().unwrap());
    if let Some(v) = env("REFINE") {
        p.numerics.refine_height_m = Some(v);
    }
    if let Some(v) = env("NEAR") {
        p.numerics.near_edge_radii = v;
    }
    if let Some(v) = env("MAXE") {
        p.numerics.max_edge_m = Some(v);
    }
    if let Some(v) = env("EMIT") {
        p.numerics.emit_edge_m = Some(v);
    }
    if let Some(v) = env("DTMAX") {
        p.numerics.dt_max_s = v;
    }
    if let Some(v) = env("DEF") {
        p.numerics.deformation_per_step = v;
    }
    if let Some(v) = env("ITER") {
        p.numerics.iterations = v as usize;
    }
    if let Some(v) = env("DT") {
        p.numerics.dt_s = Some(v);
    }
    if let Some(v) = env("GAMMA") {
        p.fluid.surface_tension_n_m = v;
    }
    if let Some(v) = env("TURN") {
        p.numerics.max_turn_rad = v;
    }
    if let Some(v) = env("BELT") {
        p.substrate_velocity_m_s = [v, 0.0];
    }
    if let Some(v) = env("STK") {
        p.numerics.surface_tension_implicitness = v;
    }
    if let Some(v) = env("JIT") {
        p.numerics.nozzle_jitter_rel = v;
    }
    if let Some(v) = env("JSEED") {
        p.numerics.jitter_seed = v as u64;
    }
    if std::env::var("RDB").is_ok() {
        p.numerics.resolve_deposit_bend = true;
    }
    if std::env::var("NOST").is_ok() {
        p.surface_tension = false;
    }
    if let Some(v) = env("FINE") {
        p = p.refined(v);
    }
    let mut sim = Simulation::new(p, NozzlePose::at_height(h)).unwrap();
    let t0 = std::time::Instant::now();
    let mut k = 0;
    let chunk = env("CHUNK").unwrap_or(0.1);
    while sim.time_s() < dur {
        if let Err(e) = sim.advance([0.0; 5], chunk) {
            println!("error {e}");
            break;
        }
        k += 1;
        if k % 10 == 0 || chunk > 0.1 {
            let s = sim.stats();
            let m = analysis::measure_coil(
                &sim.deposited(),
                sim.time_s()
                    - std::env::var("WIN")
                        .map(|v| v.parse::<f64>().unwrap())
                        .unwrap_or(3.0),
            );
            println!(
                "t={:.1} n={} dt={:.2e} rej={} dep={} {:?}",
                sim.time_s(),
                s.active_nodes,
                s.last_dt_s,
                s.rejected_steps,
                sim.deposited_len(),
                m.map(|m| (
                    m.frequency_hz,
                    m.radius_m * 1e3,
                    m.thread_radius_m * 1e3,
                    m.laying_speed_m_s * 100.0,
                    m.residual_rel,
                    m.omega_rad_s * m.radius_m * std::f64::consts::PI * m.thread_radius_m.powi(2)
                        / p.nozzle.flow_rate_m3_s
                ))
            );
        }
    }
    let dep = sim.deposited();
    if let Ok(path) = std::env::var("DEPOSIT") {
        let text: String = dep
            .iter()
            .map(|d| format!("{} {} {}\n", d.x_m, d.y_m, d.t_s))
            .collect();
        std::fs::write(path, text).unwrap();
    }
    for w in [1.0, 3.0, 6.0] {
        let spread = analysis::trace_spread_m(&dep, sim.time_s() - w);
        println!("spread over last {w} s: {:?} mm", spread.map(|s| s * 1e3));
    }
    if std::env::var("EDGES").is_ok() {
        let vs = sim.vertices();
        let vols = sim.edge_volumes();
        for e in 0..vols.len() {
            let d: f64 = (0..3)
                .map(|k| (vs[e + 1].x_m[k] - vs[e].x_m[k]).powi(2))
                .sum::<f64>()
                .sqrt();
            if vs[e].x_m[2] > 0.06 {
                println!(
                    "edge {e} z={:.2}mm len={:.3}mm vol={:.3e} a={:.4}mm vz={:.4}",
                    vs[e].x_m[2] * 1e3,
                    d * 1e3,
                    vols[e],
                    (vols[e] / (std::f64::consts::PI * d)).sqrt() * 1e3,
                    vs[e].v_m_s[2]
                );
            }
        }
    }
    if std::env::var("DUMP").is_ok() {
        dump(&sim);
    }
    let s = sim.stats();
    println!(
        "wall {:.2}s steps {} mean nodes {:.1} rtf {:.1} volerr {:.1e}",
        t0.elapsed().as_secs_f64(),
        s.steps,
        s.mean_active_nodes,
        sim.time_s() / t0.elapsed().as_secs_f64(),
        s.volume_error_rel
    );
}

#[allow(dead_code)]
fn dump(sim: &Simulation) {
    let vs = sim.vertices();
    for (i, v) in vs
        .iter()
        .enumerate()
        .skip(
            std::env::var("SKIP")
                .map(|v| v.parse().unwrap())
                .unwrap_or(0),
        )
        .take(if std::env::var("ALL").is_ok() {
            usize::MAX
        } else {
            40
        })
    {
        println!(
            "{i} {:?} z={:.3}mm a={:.3}mm x={:.3} y={:.3} v={:.2e},{:.2e},{:.2e}",
            v.kind,
            v.x_m[2] * 1e3,
            v.radius_m * 1e3,
            v.x_m[0] * 1e3,
            v.x_m[1] * 1e3,
            v.v_m_s[0],
            v.v_m_s[1],
            v.v_m_s[2]
        );
    }
}
