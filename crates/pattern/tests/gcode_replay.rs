//! Every emitted G-code file is parsed with the strict `gcode` 0.7 parser and replayed: the
//! path matches the trajectory within 0.01 mm, F stays within the profile's limits, E matches
//! the flow rate, and every move stays on the bed.

use pattern::gcode::{
    Dispense, Flavour, GcodeError, GcodeMeta, MachineProfile, TrajectorySample,
    default_valve_snippets, write_gcode,
};

/// A nozzle path at a 0.01 s control period: a wave in x-y with a slow change of height, the
/// first second straight (to exercise merging).
fn trajectory() -> Vec<TrajectorySample> {
    (0..=600)
        .map(|k| {
            let t = k as f64 * 0.01;
            let x = 0.015 * t - 0.04;
            let y = if t < 1.0 {
                0.0
            } else {
                0.01 * (2.0 * (t - 1.0)).sin()
            };
            let z = 0.05 + 0.005 * (0.5 * t).sin();
            TrajectorySample {
                t_s: t,
                x_m: x,
                y_m: y,
                z_m: z,
                phi_rad: 0.0,
                theta_rad: 0.0,
            }
        })
        .collect()
}

fn meta() -> GcodeMeta {
    GcodeMeta {
        job_id: Some("job-42".into()),
        settings_json: r#"{"target": {"preset": "sine"},
            "episodes": 10}"#
            .into(),
        flow_rate_m3_s: 2.0e-8,
        frame_turn_rad: None,
    }
}

#[derive(Debug, Default)]
struct Move {
    from: [f64; 5],
    to: [f64; 5],
    e: f64,
    feed: f64,
    rapid: bool,
}

#[derive(Debug, Default)]
struct Replay {
    moves: Vec<Move>,
    dwell_s: f64,
    relative_e: bool,
    saw: Vec<String>,
}

/// Parse strictly and replay G0/G1/G4 with modal F, G90 and M83.
fn replay(src: &str) -> Replay {
    let program = gcode::parse(src).unwrap_or_else(|d| panic!("strict parse failed: {d:?}\n{src}"));
    let mut r = Replay::default();
    let mut pos = [f64::NAN; 5]; // X Y Z A B
    let mut feed = f64::NAN;
    for block in &program.blocks {
        for code in &block.codes {
            let (kind, number, args) = match code {
                gcode::Code::General(g) => ('G', g.number.major(), &g.args),
                gcode::Code::Miscellaneous(m) => ('M', m.number.major(), &m.args),
                _ => panic!("unexpected code {code}"),
            };
            r.saw.push(format!("{kind}{number}"));
            let arg = |l: char| {
                args.iter().find(|a| a.letter == l).map(|a| match a.value {
                    gcode::Value::Literal(v) => v as f64,
                    _ => panic!("variable argument"),
                })
            };
            match (kind, number) {
                ('G', 0) | ('G', 1) => {
                    let mut to = pos;
                    for (i, l) in ['X', 'Y', 'Z', 'A', 'B'].iter().enumerate() {
                        if let Some(v) = arg(*l) {
                            to[i] = v;
                        }
                    }
                    if let Some(f) = arg('F') {
                        feed = f;
                    }
                    r.moves.push(Move {
                        from: pos,
                        to,
                        e: arg('E').unwrap_or(0.0),
                        feed,
                        rapid: number == 0,
                    });
                    pos = to;
                }
                ('G', 28) => pos = [0.0; 5],
                ('G', 4) => r.dwell_s += arg('P').unwrap_or(0.0) / 1e3,
                ('G', 20) | ('G', 91) | ('M', 82) => panic!("must not switch units/modes"),
                ('M', 83) => r.relative_e = true,
                _ => {}
            }
        }
    }
    r
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

fn point_segment(p: [f64; 3], a: [f64; 3], b: [f64; 3]) -> f64 {
    let ab = [b[0] - a[0], b[1] - a[1], b[2] - a[2]];
    let l2 = ab.iter().map(|v| v * v).sum::<f64>();
    let t = if l2 > 0.0 {
        (((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1] + (p[2] - a[2]) * ab[2]) / l2)
            .clamp(0.0, 1.0)
    } else {
        0.0
    };
    dist(p, [a[0] + t * ab[0], a[1] + t * ab[1], a[2] + t * ab[2]])
}

fn xyz(p: [f64; 5]) -> [f64; 3] {
    [p[0], p[1], p[2]]
}

/// The checks every file must pass.
fn check(
    src: &str,
    traj: &[TrajectorySample],
    profile: &MachineProfile,
    meta: &GcodeMeta,
) -> Replay {
    let r = replay(src);
    assert!(r.relative_e, "M83 missing");
    for needed in ["G21", "G90", "M83", "M400", "M84"] {
        assert!(r.saw.iter().any(|s| s == needed), "{needed} missing");
    }
    let bed = profile.bed_size_m.map(|v| v * 1e3);
    // every move inside the bed, F within limits
    for m in &r.moves {
        // unknown axes (before homing) read as NaN and are not checked
        let p = m.to.map(|v| if v.is_nan() { 0.0 } else { v });
        assert!(
            p[0] >= -1e-3 && p[0] <= bed[0] + 1e-3 && p[1] >= -1e-3 && p[1] <= bed[1] + 1e-3,
            "{p:?} off the bed"
        );
        assert!(
            p[2] >= -1e-3 && p[2] <= bed[2] + 1e-3,
            "{p:?} above the bed's z range"
        );
        if !m.rapid {
            assert!(
                m.feed <= profile.max_feed_mm_min * (1.0 + 1e-6),
                "F {} over the limit",
                m.feed
            );
            assert!(
                m.feed >= profile.min_feed_mm_min * (1.0 - 1e-6),
                "F {} under the limit",
                m.feed
            );
        }
    }
    // the printing moves: G1 with XYZ motion
    let print: Vec<&Move> = r
        .moves
        .iter()
        .filter(|m| !m.rapid && m.from[0].is_finite() && dist(xyz(m.from), xyz(m.to)) > 0.0)
        .collect();
    let machine: Vec<[f64; 3]> = traj
        .iter()
        .map(|s| {
            [
                (s.x_m + profile.origin_m[0]) * 1e3,
                (s.y_m + profile.origin_m[1]) * 1e3,
                s.z_m * 1e3,
            ]
        })
        .collect();
    // path within 0.01 mm both ways
    for (i, p) in machine.iter().enumerate() {
        let d = print
            .iter()
            .map(|m| point_segment(*p, xyz(m.from), xyz(m.to)))
            .fold(f64::INFINITY, f64::min);
        assert!(
            d <= 0.01,
            "trajectory sample {i} is {d} mm from the G-code path"
        );
    }
    for m in &print {
        let d = machine
            .windows(2)
            .map(|w| point_segment(xyz(m.to), w[0], w[1]))
            .fold(f64::INFINITY, f64::min);
        assert!(
            d <= 0.01,
            "G-code vertex {:?} is {d} mm from the trajectory",
            m.to
        );
    }
    // timing: replayed print time equals the trajectory's duration
    let t_print: f64 = print
        .iter()
        .map(|m| dist(xyz(m.from), xyz(m.to)) / m.feed * 60.0)
        .sum();
    let duration = traj.last().unwrap().t_s - traj[0].t_s;
    assert!(
        (t_print - duration).abs() < 1e-3 * duration,
        "print time {t_print} s vs trajectory {duration} s"
    );
    // E: each segment dispenses Q dt / area
    if let Dispense::EAxis { plunger_diameter_m } = &profile.dispense {
        let per_mm3 = match plunger_diameter_m {
            Some(d) => 1.0 / (std::f64::consts::PI * (d * 1e3 / 2.0).powi(2)),
            None => 1.0,
        };
        let e_rate = meta.flow_rate_m3_s * 1e9 * per_mm3; // E per second
        for m in &print {
            let dt = dist(xyz(m.from), xyz(m.to)) / m.feed * 60.0;
            assert!(
                (m.e - e_rate * dt).abs() <= 1e-3 * e_rate * dt + 1.5e-6,
                "E {} vs {}",
                m.e,
                e_rate * dt
            );
        }
        let e_total: f64 = print.iter().map(|m| m.e).sum();
        assert!((e_total - e_rate * duration).abs() < 1e-3 * e_rate * duration);
    } else {
        assert!(
            print.iter().all(|m| m.e == 0.0),
            "no E words without an E-axis dispenser"
        );
    }
    r
}

#[test]
fn marlin_e_axis_file_replays_onto_the_trajectory() {
    let traj = trajectory();
    let profile = MachineProfile::default();
    let m = meta();
    let src = write_gcode(&traj, &profile, &m).unwrap();
    assert!(src.starts_with("; generated by ropetrick-pattern"));
    for key in [
        "; job: job-42",
        "; units: mm",
        "; flavour: marlin",
        "; bbox_mm:",
        "; estimated_time_s:",
        "; path_length_mm:",
    ] {
        assert!(src.contains(key), "header lacks {key}");
    }
    let settings = src.lines().find(|l| l.starts_with("; settings: ")).unwrap();
    let v: serde_json::Value = serde_json::from_str(&settings["; settings: ".len()..]).unwrap();
    assert_eq!(v["episodes"], 10);
    let r = check(&src, &traj, &profile, &m);
    // the straight first second is merged: far fewer G1 lines than samples
    let g1 = r.moves.iter().filter(|m| !m.rapid).count();
    assert!(
        g1 < traj.len() - 50,
        "{g1} G1 moves for {} samples",
        traj.len()
    );
    // the end: raise after the print, then M400, M84 last
    let tail: Vec<&str> = src.lines().rev().take(2).collect();
    assert!(
        tail[0].starts_with("M84") && tail[1].starts_with("M400"),
        "{tail:?}"
    );
}

#[test]
fn volumetric_klipper_and_reprap_files_replay() {
    let traj = trajectory();
    for flavour in [Flavour::Klipper, Flavour::Reprap] {
        let profile = MachineProfile {
            flavour,
            dispense: Dispense::EAxis {
                plunger_diameter_m: None,
            },
            begin: vec![],
            ..MachineProfile::default()
        };
        let src = write_gcode(&traj, &profile, &meta()).unwrap();
        check(&src, &traj, &profile, &meta());
    }
}

#[test]
fn digital_valve_file_has_snippets_and_no_e() {
    let traj = trajectory();
    let profile = MachineProfile {
        dispense: default_valve_snippets(Flavour::Marlin, "6"),
        ..MachineProfile::default()
    };
    let src = write_gcode(&traj, &profile, &meta()).unwrap();
    let r = check(&src, &traj, &profile, &meta());
    assert_eq!(src.matches("M42 P6 S255").count(), 1);
    assert_eq!(src.matches("M42 P6 S0").count(), 1);
    assert!(
        r.dwell_s >= profile.dwell_after_on_s - 1e-9,
        "dwell {}",
        r.dwell_s
    );
    // valve opens before the first print move and closes after the last
    let on = src.find("M42 P6 S255").unwrap();
    let off = src.find("M42 P6 S0").unwrap();
    let first_g1 = src.find("\nG1 X").unwrap();
    let last_g1 = src.rfind("\nG1 X").unwrap();
    assert!(on < first_g1 && off > last_g1);
}

#[test]
fn tilt_needs_a_five_axis_profile() {
    let mut traj = trajectory();
    for s in traj.iter_mut().skip(100) {
        s.theta_rad = 0.1;
        s.phi_rad = 0.5;
    }
    let err = write_gcode(&traj, &MachineProfile::default(), &meta()).unwrap_err();
    assert!(
        matches!(err, GcodeError::TiltNeedsFiveAxis { index: 100, .. }),
        "{err}"
    );
    assert!(err.to_string().contains("five_axis"));
    let profile = MachineProfile {
        five_axis: true,
        ..MachineProfile::default()
    };
    let src = write_gcode(&traj, &profile, &meta()).unwrap();
    let r = check(&src, &traj, &profile, &meta());
    let last = r.moves.iter().rev().find(|m| !m.rapid).unwrap();
    let (a, b) = pattern::gcode::tilt_to_ab_deg(0.5, 0.1);
    assert!(
        (last.to[3] - a).abs() < 1e-3 && (last.to[4] - b).abs() < 1e-3,
        "{:?} vs {a} {b}",
        last.to
    );
}

#[test]
fn refusals_name_the_problem() {
    let traj = trajectory();
    let slow = MachineProfile {
        max_feed_mm_min: 100.0,
        travel_feed_mm_min: 100.0,
        ..MachineProfile::default()
    };
    assert!(matches!(
        write_gcode(&traj, &slow, &meta()),
        Err(GcodeError::FeedOutOfRange { .. })
    ));
    let small = MachineProfile {
        bed_size_m: [0.05, 0.05, 0.1],
        origin_m: [0.025, 0.025],
        ..MachineProfile::default()
    };
    assert!(matches!(
        write_gcode(&traj, &small, &meta()),
        Err(GcodeError::OutsideBed { .. })
    ));
    let bad = MachineProfile {
        begin: vec!["G20".into()],
        ..MachineProfile::default()
    };
    let e = write_gcode(&traj, &bad, &meta()).unwrap_err();
    assert!(e.to_string().contains("begin[0]"), "{e}");
    let mut back = trajectory();
    back[10].t_s = back[9].t_s;
    assert!(matches!(
        write_gcode(&back, &MachineProfile::default(), &meta()),
        Err(GcodeError::InvalidTrajectory { index: 10, .. })
    ));
    let profile: Result<MachineProfile, _> = serde_json::from_str(r#"{"flavor": "marlin"}"#);
    assert!(profile.is_err(), "unknown profile keys are refused");
    let profile: MachineProfile =
        serde_json::from_str(r#"{"flavour": "klipper", "dispense": {"mode": "none"}}"#).unwrap();
    assert_eq!(profile.flavour, Flavour::Klipper);
}

/// E per second the default syringe profile must dispense for `meta()`'s flow rate.
fn syringe_e_per_second(profile: &MachineProfile) -> f64 {
    let Dispense::EAxis {
        plunger_diameter_m: Some(d),
    } = profile.dispense
    else {
        unreachable!("the default profile dispenses with a syringe on E")
    };
    meta().flow_rate_m3_s * 1e9 / (std::f64::consts::PI * (d * 1e3 / 2.0).powi(2))
}

#[test]
fn a_pause_dispenses_in_place_and_e_totals_the_flow() {
    // still for 0.5 s in the middle: E-only moves (strict-parseable) carry the flow
    let traj: Vec<TrajectorySample> = (0..=300)
        .map(|k| {
            let t = k as f64 * 0.01;
            let moving = if t < 1.0 {
                t
            } else if t < 1.5 {
                1.0
            } else {
                t - 0.5
            };
            TrajectorySample {
                t_s: t,
                x_m: 0.01 * moving,
                y_m: 0.0,
                z_m: 0.05,
                phi_rad: 0.0,
                theta_rad: 0.0,
            }
        })
        .collect();
    let profile = MachineProfile::default();
    let src = write_gcode(&traj, &profile, &meta()).unwrap();
    let r = replay(&src);
    let e_rate = syringe_e_per_second(&profile);
    let e_total: f64 = r.moves.iter().map(|m| m.e).sum();
    let expected = e_rate * (3.0 + profile.dwell_after_on_s);
    assert!(
        (e_total - expected).abs() < 1e-3 * expected,
        "E {e_total} vs {expected}"
    );
    assert!(
        src.lines().any(|l| l.starts_with("G1 E")),
        "the pause is written as E-only moves"
    );
}

#[test]
fn a_nozzle_creeping_below_the_slowest_feed_is_written_as_dwell_plus_move() {
    // 2 s at 0.3 mm/min (slower than the default profile's 1 mm/min floor): a policy that
    // nearly holds still. The file must keep the path, the print time and the dispensed volume.
    let creep_m_s = 0.3e-3 / 60.0;
    let traj: Vec<TrajectorySample> = (0..=200)
        .map(|k| {
            let t = k as f64 * 0.01;
            TrajectorySample {
                t_s: t,
                // a slight bend every sample so the collinear merge keeps each segment
                x_m: creep_m_s * t,
                y_m: 2e-8 * (k % 2) as f64,
                z_m: 0.05,
                phi_rad: 0.0,
                theta_rad: 0.0,
            }
        })
        .collect();
    let profile = MachineProfile::default();
    let src = write_gcode(&traj, &profile, &meta()).expect("creeping path is writable");
    let r = replay(&src);
    let e_rate = syringe_e_per_second(&profile);
    let mut motion_s = 0.0;
    let mut in_place_s = 0.0;
    for m in r.moves.iter().filter(|m| !m.rapid && m.from[0].is_finite()) {
        assert!(
            m.feed >= profile.min_feed_mm_min * (1.0 - 1e-6),
            "F {} under the floor",
            m.feed
        );
        let len = dist(xyz(m.from), xyz(m.to));
        if len > 0.0 {
            motion_s += len / m.feed * 60.0;
        } else {
            // E-only move: its duration is E over the E feed rate
            in_place_s += m.e / m.feed * 60.0;
        }
    }
    // the final position is where the trajectory ends
    let end = r
        .moves
        .iter()
        .rev()
        .find(|m| !m.rapid)
        .map(|m| m.to)
        .unwrap();
    let want_x_mm = (traj.last().unwrap().x_m + profile.origin_m[0]) * 1e3;
    assert!(
        (end[0] - want_x_mm).abs() < 0.01,
        "{} vs {want_x_mm}",
        end[0]
    );
    // time: moving + dispensing in place = the trajectory's 2 s
    let total = motion_s + in_place_s - profile.dwell_after_on_s;
    assert!((total - 2.0).abs() < 2e-3, "print time {total} s vs 2 s");
    // volume: E totals the flow over the whole time
    let e_total: f64 = r.moves.iter().map(|m| m.e).sum();
    let expected = e_rate * (2.0 + profile.dwell_after_on_s);
    assert!(
        (e_total - expected).abs() < 1e-3 * expected,
        "E {e_total} vs {expected}"
    );
}
