//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

/// The repository root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// A test fixture.
pub fn fixture(name: &str) -> PathBuf {
    root().join("tests/fixtures").join(name)
}

/// Whether the Python reference packages are importable. Where they are not,
/// the caller skips with a message; in CI (`CI` set) that is a failure instead.
pub fn python_ready() -> bool {
    static READY: OnceLock<bool> = OnceLock::new();
    let ready = *READY.get_or_init(|| {
        Command::new("python3")
            .args([
                "-c",
                "import mcap, mcap_ros2, mcap_ros1, mcap_protobuf, foxglove_schemas_protobuf, numpy",
            ])
            .status()
            .is_ok_and(|s| s.success())
    });
    if !ready {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI must install tests/requirements.txt"
        );
        eprintln!("SKIP: the Python reference readers are not installed (pip install -r tests/requirements.txt)");
    }
    ready
}

/// Run `tests/python/check_output.py` with `args`; panics with its message on failure.
pub fn check_with_python(args: &[&Path]) -> String {
    let mut cmd = Command::new("python3");
    cmd.arg(root().join("tests/python/check_output.py"));
    cmd.args(args);
    let out = cmd.output().expect("python3 runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "python check failed: {stderr}");
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// The shared data folder (`../shared/data`), or `None` with a message.
pub fn shared_data(sub: &str) -> Option<PathBuf> {
    let dir = root().join("../shared/data").join(sub);
    if dir.exists() {
        Some(dir)
    } else {
        eprintln!(
            "SKIP: {} is absent (the team's shared data is not beside this clone)",
            dir.display()
        );
        None
    }
}

/// A free TCP port on 127.0.0.1 (bound, then released for the caller's process).
pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Whether python3 can import `modules` (e.g. "zenoh, mcap_ros2"). Where it
/// cannot, the caller skips with a message naming `what`; under `CI` that fails.
pub fn python_imports(modules: &str, what: &str) -> bool {
    let ok = Command::new("python3")
        .args(["-c", &format!("import {modules}")])
        .status()
        .is_ok_and(|s| s.success());
    if !ok {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI must install {what} (tests/requirements.txt)"
        );
        eprintln!("SKIP: {what} is not installed (pip install -r tests/requirements.txt)");
    }
    ok
}

/// Build `file` and run it to its end; any error fails the test.
pub fn run_to_end(file: &lidarflow::pipeline::PipelineFile) -> lidarflow::RunReport {
    file.build(&lidarflow::pipeline::BuildContext::default())
        .unwrap()
        .run(&Default::default())
        .unwrap()
        .into_result()
        .unwrap()
}

/// [`run_to_end`] of pipeline text; `origin` names it in errors.
pub fn run_text(text: &str, origin: &str) -> lidarflow::RunReport {
    run_to_end(&lidarflow::pipeline::PipelineFile::parse(text, origin).unwrap())
}
