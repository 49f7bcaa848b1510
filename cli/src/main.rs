//! The `ropetrick` command (placeholder).
fn main() {}
