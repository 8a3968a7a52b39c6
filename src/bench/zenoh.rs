//! One Zenoh hop for a 125k-point cloud between two sessions on loopback:
//! encode (PointCloud2 CDR), put, receive, decode; against the same payload
//! moved without encoding or decoding, in the same run; and the processed
//! frame as it crosses an edge between processes (`lidarflow.EdgeFrame`). The
//! peer, the Python `eclipse-zenoh` package moving the same payload sizes
//! (`tests/python/zenoh_hop.py`), runs in the same call.

use std::time::{Duration, Instant};

use zenoh::bytes::ZBytes;
use zenoh::qos::CongestionControl;
use zenoh::Wait;

use super::median;
use lidarflow::dist::codec::{self, EncodeOptions};
use lidarflow::error::{Error, Result};
use lidarflow::frame::Frame;
use lidarflow::io::cloud::CloudFormat;
use lidarflow::io::labelled::encode_labels;
use lidarflow::io::packed::LABELLED_POINT_STEP;
use lidarflow::io::zenoh_session::open_session_shm;
use lidarflow::ops::{labelled_payload, shm_pool};

/// A peer session on loopback, listening on and/or connecting to `port`.
fn session(listen: Option<u16>, connect: Option<u16>, shm: bool) -> Result<zenoh::Session> {
    let endpoint = |p: Option<u16>| p.map(|p| format!("tcp/127.0.0.1:{p}")).into_iter().collect::<Vec<_>>();
    open_session_shm("peer", &endpoint(connect), &endpoint(listen), false, shm)
}

/// The Python peer's p50 and p99 (ms) for each payload size, or why it did not run.
fn python_peer(sizes: &[usize], runs: usize, shm: bool) -> std::result::Result<Vec<(f64, f64)>, String> {
    let sizes_arg = sizes.iter().map(usize::to_string).collect::<Vec<_>>().join(",");
    let runs = runs.to_string();
    let mut args: Vec<&std::ffi::OsStr> = ["--sizes", &sizes_arg, "--runs", &runs].map(AsRef::as_ref).to_vec();
    if !shm {
        args.push("--no-shm".as_ref());
    }
    let v = super::python_peer("zenoh_hop.py", &args)?;
    sizes
        .iter()
        .map(|size| {
            let row = &v[size.to_string()];
            match (row[0].as_f64(), row[1].as_f64()) {
                (Some(p50), Some(p99)) => Ok((p50, p99)),
                _ => Err(format!("zenoh_hop.py: no figure for {size} bytes")),
            }
        })
        .collect()
}

/// p50 and p99 one-way latency (ms) of `runs` messages; `decode` runs on the receiver.
fn hop(
    pubs: &zenoh::Session,
    subs: &zenoh::Session,
    key: &str,
    runs: usize,
    make: &dyn Fn() -> zenoh::bytes::ZBytes,
    decode: fn(&zenoh::bytes::ZBytes) -> usize,
) -> Result<(f64, f64, usize)> {
    let (tx, rx) = crossbeam_channel::unbounded::<(Instant, usize)>();
    let _sub = subs
        .declare_subscriber(key)
        .callback(move |s| {
            let n = decode(s.payload());
            let _ = tx.send((Instant::now(), n));
        })
        .wait()
        .map_err(|e| Error::msg(e.to_string()))?;
    let publisher = pubs
        .declare_publisher(key.to_string())
        .congestion_control(CongestionControl::Block)
        .wait()
        .map_err(|e| Error::msg(e.to_string()))?;
    let deadline = Instant::now() + Duration::from_secs(10);
    while !publisher
        .matching_status()
        .wait()
        .map(|m| m.matching())
        .unwrap_or(false)
    {
        if Instant::now() > deadline {
            return Err(Error::msg("the two loopback sessions never matched"));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let mut times = Vec::with_capacity(runs);
    let mut points = 0;
    for _ in 0..runs {
        let t0 = Instant::now();
        publisher.put(make()).wait().map_err(|e| Error::msg(e.to_string()))?;
        let (t1, n) = rx
            .recv_timeout(Duration::from_secs(5))
            .map_err(|_| Error::msg("a message was lost"))?;
        times.push(t1.duration_since(t0).as_secs_f64() * 1e3);
        points = n;
    }
    let p99 = {
        let mut t = times.clone();
        t.sort_by(f64::total_cmp);
        t[(t.len() * 99 / 100).min(t.len() - 1)]
    };
    Ok((median(times), p99, points))
}

/// Run the benchmark with Zenoh's shared memory on or off; returns the report text.
pub fn run(frame: Frame, runs: usize, shm: bool) -> Result<String> {
    let port = super::free_loopback_port()?;
    let a = session(Some(port), None, shm)?;
    let b = session(None, Some(port), shm)?;
    let n = frame.len();
    let mut encoded = Vec::new();
    encode_labels(&frame, true, &mut encoded);
    let bytes = encoded.len();
    // The same bytes, not encoded or decoded; a fresh copy per message, as the Python peer makes.
    let (raw50, raw99, _) = hop(&a, &b, "lidarflow-bench/raw", runs, &|| encoded.clone().into(), |d| {
        d.len()
    })?;
    let decode_cloud = |d: &ZBytes| {
        CloudFormat::Ros2
            .decode(&d.to_bytes(), &["semantic"])
            .map_or(0, |m| m.cloud.points.len())
    };
    // Encoded into a Vec the transport then copies into its shared memory (the sink before).
    let (full50, full99, points) = hop(
        &a,
        &b,
        "lidarflow-bench/cloud",
        runs,
        &|| {
            let mut out = Vec::new();
            encode_labels(&frame, true, &mut out);
            out.into()
        },
        decode_cloud,
    )?;
    if points != n {
        return Err(Error::msg(format!("decoded {points} points, sent {n}")));
    }
    // As the sink publishes: encoded straight into a buffer of the session's pool (a Vec without shared memory).
    let pool = shm_pool(&a);
    let (direct50, direct99, points) = hop(
        &a,
        &b,
        "lidarflow-bench/cloud-direct",
        runs,
        &|| labelled_payload(&frame, true, pool.as_ref()),
        decode_cloud,
    )?;
    if points != n {
        return Err(Error::msg(format!("decoded {points} points, sent {n}")));
    }
    // What crosses an edge between processes: the whole processed frame.
    let mut processed = frame.clone();
    lidarflow::geometry::annotate(&mut processed, lidarflow::geometry::GeometryConfig::default());
    lidarflow::cluster::annotate(&mut processed, lidarflow::cluster::ExpandConfig::OUTDOOR)?;
    let edge_bytes = codec::encode(&processed, 0, EncodeOptions::default()).len();
    let (edge50, edge99, edge_points) = hop(
        &a,
        &b,
        "lidarflow-bench/edge",
        runs,
        &|| codec::encode(&processed, 0, EncodeOptions::default()).into(),
        |d| codec::decode(&d.to_bytes()).map_or(0, |f| f.len()),
    )?;
    if edge_points != n {
        return Err(Error::msg(format!("decoded {edge_points} edge-frame points, sent {n}")));
    }
    let peer = match python_peer(&[bytes, edge_bytes], runs, shm) {
        Ok(rows) => format!(
            "{:<48} {:>8.3} {:>8.3}\n{:<48} {:>8.3} {:>8.3}\n\
             ratio, payload only: lidarflow {:.2}x the Python peer's p50\n",
            format!("peer, Python eclipse-zenoh: {:.2} MB payload", bytes as f64 / 1e6),
            rows[0].0,
            rows[0].1,
            format!("peer, Python eclipse-zenoh: {:.2} MB payload", edge_bytes as f64 / 1e6),
            rows[1].0,
            rows[1].1,
            raw50 / rows[0].0,
        ),
        Err(why) => format!("peer, Python eclipse-zenoh: not run ({why})\n"),
    };
    // Close both sessions (the pool's buffers first) while the process is whole: a session left to
    // be torn down at exit can find Zenoh's statics already gone (a panic on a `net` thread).
    let in_place_shm = pool.is_some();
    drop(pool);
    for s in [&a, &b] {
        let _ = s.close().wait();
    }
    let transport = if shm {
        format!(
            "large payloads through shared memory, a {} MiB pool",
            lidarflow::io::zenoh_session::SHM_POOL_BYTES >> 20
        )
    } else {
        "shared memory off: every payload through the socket".to_string()
    };
    Ok(format!(
        "zenoh: one hop between two peer sessions linked over tcp/127.0.0.1 ({transport}), {runs} messages, labelled cloud of {n} points ({:.2} MB, {} B/point)\n\
         {:<48} {:>8} {:>8}\n\
         {:<48} {:>8.3} {:>8.3}\n\
         {:<48} {:>8.3} {:>8.3}\n\
         {:<48} {:>8.3} {:>8.3}\n\
         {:<48} {:>8.3} {:>8.3}\n\
         {peer}\
         one hop of the labelled cloud as the sink sends it (encoded in place): {:.3} ms p50, goal under 1 ms ({}); \
         encoding and decoding add {:.3} ms to the payload's hop through a Vec, {:.3} ms in place\n",
        bytes as f64 / 1e6,
        LABELLED_POINT_STEP,
        "", "p50 ms", "p99 ms",
        "payload only (a copy per message, no encoding)", raw50, raw99,
        "encode PointCloud2 + put + receive + decode", full50, full99,
        format!("the same, encoded in place{}", if in_place_shm { " (shared memory)" } else { "" }), direct50, direct99,
        format!("edge frame, processed ({:.2} MB): encode..decode", edge_bytes as f64 / 1e6), edge50, edge99,
        direct50,
        if direct50 < 1.0 { "met" } else { "not met" },
        full50 - raw50,
        direct50 - raw50,
    ))
}
