//! `lidarflow run --status`: a live run prints a status line every interval on
//! stderr, and stays quiet when stderr is not a terminal unless asked.

mod common;

use std::process::{Command, Stdio};
use std::time::Duration;

/// A source that never ends (20 frames a second) into a sink.
const ENDLESS: &str = r#"
[[node]]
id = "source"
op = "bench-source"
frames = 0
points = 2000
rate_hz = 20.0

[[node]]
id = "stage"
op = "identity"
inputs = ["source"]

[[node]]
id = "sink"
op = "null-sink"
inputs = ["stage"]
"#;

/// Run the endless pipeline with `args` for `for_how_long`, stop it with
/// SIGINT, and return its exit code and stderr.
fn run_for(args: &[&str], for_how_long: Duration) -> (Option<i32>, String) {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("endless.toml");
    std::fs::write(&file, ENDLESS).unwrap();
    let child = Command::new(env!("CARGO_BIN_EXE_lidarflow"))
        .arg("run")
        .arg(&file)
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(for_how_long);
    // SAFETY: signalling our own child by its pid.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGINT) }, 0);
    let out = child.wait_with_output().unwrap();
    (out.status.code(), String::from_utf8_lossy(&out.stderr).into_owned())
}

#[test]
fn a_live_run_asked_for_status_prints_a_line_per_interval_naming_every_node() {
    let (code, stderr) = run_for(&["--status", "250ms"], Duration::from_millis(2_000));
    assert_eq!(code, Some(130), "interrupted: {stderr}");
    let lines: Vec<&str> = stderr.lines().filter(|l| l.contains("in/out:")).collect();
    assert!(lines.len() >= 4, "one line every 250 ms for 2 s: {stderr}");
    for line in &lines {
        assert!(
            line.contains("source 0/") && line.contains("| stage ") && line.contains("| sink "),
            "{line}"
        );
    }
    // The counts grow: frames keep arriving at 20 a second.
    let sink_count = |line: &str| -> u64 {
        let after = line.split("| sink ").nth(1).unwrap();
        after.split('/').next().unwrap().parse().unwrap()
    };
    assert!(sink_count(lines.last().unwrap()) > sink_count(lines[0]), "{lines:?}");
}

#[test]
fn without_a_terminal_a_live_run_is_quiet_unless_asked() {
    let (code, stderr) = run_for(&[], Duration::from_millis(1_200));
    assert_eq!(code, Some(130), "{stderr}");
    assert!(!stderr.contains("in/out:"), "{stderr}");
    let (_, stderr) = run_for(&["--status", "off"], Duration::from_millis(600));
    assert!(!stderr.contains("in/out:"), "{stderr}");
}
