//! Run a CONFIG JSON file through `config::run` and print the stats (development aid; the
//! product's command is `ropetrick simulate`).
fn main() {
    for path in std::env::args().skip(1) {
        let text = std::fs::read_to_string(&path).expect("readable file");
        let cfg: viscous_thread::config::SimConfig =
            serde_json::from_str(&text).expect("valid CONFIG");
        match viscous_thread::config::run(&cfg, &mut |_| {}) {
            Ok(r) => println!(
                "{path}: {} deposited, {} contact, {} nozzle samples, stats {:?}",
                r.deposited.len(),
                r.contact.len(),
                r.nozzle.len(),
                r.stats
            ),
            Err(e) => println!("{path}: error {e}"),
        }
    }
}
