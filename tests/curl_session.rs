//! README's curl session (tests/curl-session.sh) against a live `ropetrick serve`: it creates
//! a job from a preset and one from an SVG file, follows them, downloads the G-code and runs a
//! study of two heights to `succeeded`.

use std::process::Command;

use ropetrick_e2e::{Service, serial};

#[test]
fn the_readme_curl_session_runs() {
    let _serial = serial();
    let service = Service::start(1).expect("service starts");
    let out = tempfile::tempdir().unwrap();
    let script = concat!(env!("CARGO_MANIFEST_DIR"), "/curl-session.sh");
    let output = Command::new("bash")
        .arg(script)
        .arg(service.url(""))
        .env("EPISODES", "2")
        .env("OUT", out.path())
        .output()
        .expect("running bash");
    let stdout = String::from_utf8_lossy(&output.stdout);
    assert!(
        output.status.success(),
        "stdout:\n{stdout}\nstderr:\n{}\nservice log:\n{}",
        String::from_utf8_lossy(&output.stderr),
        service.log_tail()
    );
    assert!(
        stdout
            .lines()
            .any(|l| l.starts_with("study ") && l.ends_with(" succeeded")),
        "the study succeeded; stdout:\n{stdout}"
    );
    let gcode_files: Vec<_> = std::fs::read_dir(out.path())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.path().extension().is_some_and(|x| x == "gcode"))
        .collect();
    assert_eq!(
        gcode_files.len(),
        2,
        "two G-code downloads; stdout:\n{stdout}"
    );
    for file in gcode_files {
        let text = std::fs::read_to_string(file.path()).unwrap();
        let moves = ropetrick_e2e::gcode_moves(&text).expect("the G-code parses");
        assert!(
            moves.iter().any(|m| m.g == 1),
            "G1 moves in {}",
            file.path().display()
        );
    }
}
