//! Benchmarks run by `lidarflow bench`: each measures lidarflow against a peer
//! in the same run and reports the ratio.

pub mod detect;
#[cfg(feature = "zenoh")]
pub mod distributed;
pub mod expand;
pub mod mcap;
pub mod merge;
pub mod pipeline;
pub mod runtime;
pub mod segment;
pub mod sim;
pub mod waymo;
#[cfg(feature = "zenoh")]
pub mod zenoh;

use std::time::Duration;

/// CPU time used by the whole process so far (all threads, ended ones included).
pub fn process_cpu_time() -> Duration {
    // SAFETY: getrusage only writes into the struct we hand it.
    let usage = unsafe {
        let mut usage = std::mem::zeroed::<libc::rusage>();
        libc::getrusage(libc::RUSAGE_SELF, &mut usage);
        usage
    };
    let tv = |t: libc::timeval| Duration::new(t.tv_sec as u64, (t.tv_usec as u32) * 1000);
    tv(usage.ru_utime) + tv(usage.ru_stime)
}

/// Run the Python peer `tests/python/SCRIPT` with `args` and read the JSON
/// it prints, or say why it did not run.
pub fn python_peer(script: &str, args: &[&std::ffi::OsStr]) -> std::result::Result<serde_json::Value, String> {
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/python")
        .join(script);
    let out = std::process::Command::new("python3")
        .arg(&script)
        .args(args)
        .output()
        .map_err(|e| format!("cannot run python3: {e}"))?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        return Err(format!(
            "{} failed: {}; pip install -r tests/requirements.txt",
            script.display(),
            err.lines().last().unwrap_or("no output")
        ));
    }
    serde_json::from_slice(&out.stdout).map_err(|e| format!("{}: unreadable output: {e}", script.display()))
}

/// The median of some measurements.
pub fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(|a, b| a.total_cmp(b));
    xs[xs.len() / 2]
}

/// A free TCP port on 127.0.0.1 (bound, then released for the benchmark's sessions).
pub fn free_loopback_port() -> lidarflow::Result<u16> {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .map(|a| a.port())
        .map_err(|e| lidarflow::Error::msg(format!("no free loopback port: {e}")))
}
