//! `lidarflow bench waymo`: frames per second of `convert waymo` on simulated
//! full-size frames (five LiDARs as the Open Dataset has them: the top one
//! 64 × 2650 with both returns and per-pixel poses, four short-range ones
//! 200 × 600), range images zlib-compressed and framed as a TFRecord segment.
//! Against the sensor's 10 Hz and the goal of 20 frames/s.

use std::io::Write;
use std::time::Instant;

use lidarflow::convert::waymo::proto::{
    Context, Frame, Laser, LaserCalibration, MatrixFloat, MatrixShape, RangeImage, Transform,
};
use lidarflow::convert::waymo::tfrecord::{write_record, TfRecordReader};
use lidarflow::convert::waymo::{convert_segment, decode_frame, to_frame, WaymoOptions};
use lidarflow::rng::Rng;
use lidarflow::Result;
use prost::Message;

/// What the benchmark measured.
pub struct WaymoFigures {
    /// Frames converted.
    pub frames: usize,
    /// Points per frame (all LiDARs, both returns).
    pub points_per_frame: f64,
    /// Frames per second, wall clock, TFRecord in to drive log out.
    pub frames_per_s: f64,
    /// Frames per second of reading and decoding alone (records, zlib, points), no log written.
    pub decode_frames_per_s: f64,
    /// The numpy peer's frames per second (records, zlib, points; no log), or why it did not run.
    pub peer_frames_per_s: std::result::Result<f64, String>,
    /// Size of the drive log written, bytes per frame.
    pub log_bytes_per_frame: f64,
    /// Threads rayon had.
    pub threads: usize,
}

impl WaymoFigures {
    /// The report `lidarflow bench waymo` prints.
    pub fn report(&self) -> String {
        format!(
            "convert waymo, {} simulated full-size frames ({:.0} points each, 5 LiDARs), {} threads:\n  \
             {:.1} frames/s ({:.1} ms per frame); the sensor delivers 10 frames/s, the goal is 20 ({:.2}× of it)\n  \
             reading and decoding alone (no drive log written): {:.1} frames/s\n  \
             drive log: {:.2} MB per frame\n  \
             {}\n",
            self.frames,
            self.points_per_frame,
            self.threads,
            self.frames_per_s,
            1e3 / self.frames_per_s,
            self.frames_per_s / 20.0,
            self.decode_frames_per_s,
            self.log_bytes_per_frame / 1e6,
            match &self.peer_frames_per_s {
                Ok(peer) => format!(
                    "peer, the same decoding in numpy (tests/python/waymo_points.py): {peer:.1} frames/s; \
                     lidarflow's decoding {:.1}× it, the whole conversion {:.1}×",
                    self.decode_frames_per_s / peer,
                    self.frames_per_s / peer
                ),
                Err(why) => format!("peer, numpy (tests/python/waymo_points.py): not run ({why})"),
            }
        )
    }
}

fn zlib(bytes: &[u8]) -> Vec<u8> {
    let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::default());
    z.write_all(bytes).expect("in memory");
    z.finish().expect("in memory")
}

fn matrix(data: Vec<f32>, dims: [i32; 3]) -> Vec<u8> {
    zlib(
        &MatrixFloat {
            data,
            shape: Some(MatrixShape { dims: dims.to_vec() }),
        }
        .encode_to_vec(),
    )
}

fn transform(yaw: f64, t: [f64; 3]) -> Transform {
    let (s, c) = yaw.sin_cos();
    Transform {
        transform: vec![
            c, -s, 0.0, t[0], s, c, 0.0, t[1], 0.0, 0.0, 1.0, t[2], 0.0, 0.0, 0.0, 1.0,
        ],
    }
}

/// A range image of `rows × cols` where a share `valid` of pixels has a
/// return: ranges of a street (ground ahead, walls beside), a little noise.
fn range_image(rows: usize, cols: usize, valid: f32, max_range: f32, rng: &mut Rng) -> Vec<f32> {
    let mut data = vec![0f32; rows * cols * 4];
    for row in 0..rows {
        for col in 0..cols {
            if rng.unit() >= valid {
                continue;
            }
            let base =
                2.0 + max_range * ((row + 1) as f32 / rows as f32) * (0.6 + 0.4 * ((col as f32) * 0.01).sin().abs());
            let px = &mut data[(row * cols + col) * 4..][..4];
            px[0] = base + 0.02 * rng.unit();
            px[1] = rng.unit();
            px[2] = 0.1 * rng.unit();
        }
    }
    data
}

/// One full-size frame message.
fn frame(k: u64, rng: &mut Rng) -> Frame {
    let (top_rows, top_cols) = (64usize, 2650usize);
    let inclinations: Vec<f64> = (0..top_rows)
        .map(|r| (-17.6 + 20.0 * r as f64 / 63.0).to_radians())
        .collect();
    // The top LiDAR's per-pixel vehicle pose: moving 1.5 m during the sweep.
    let mut pose = vec![0f32; top_rows * top_cols * 6];
    for (p, px) in pose.chunks_exact_mut(6).enumerate() {
        px[3] = 1.5 * (p % top_cols) as f32 / top_cols as f32;
    }
    let top = Laser {
        name: Some(1),
        ri_return1: Some(RangeImage {
            range_image_compressed: Some(matrix(range_image(top_rows, top_cols, 0.95, 75.0, rng), [64, 2650, 4])),
            range_image_pose_compressed: Some(matrix(pose, [64, 2650, 6])),
            segmentation_label_compressed: None,
        }),
        ri_return2: Some(RangeImage {
            range_image_compressed: Some(matrix(range_image(top_rows, top_cols, 0.05, 75.0, rng), [64, 2650, 4])),
            // As in the Open Dataset: the pose comes with the first return only.
            range_image_pose_compressed: None,
            segmentation_label_compressed: None,
        }),
    };
    let mut lasers = vec![top];
    let mut calibrations = vec![LaserCalibration {
        name: Some(1),
        beam_inclinations: inclinations,
        beam_inclination_min: None,
        beam_inclination_max: None,
        extrinsic: Some(transform(0.0, [1.43, 0.0, 2.18])),
    }];
    use std::f64::consts::{FRAC_PI_2, PI};
    for (name, yaw) in [(2, 0.0), (3, FRAC_PI_2), (4, -FRAC_PI_2), (5, PI)] {
        lasers.push(Laser {
            name: Some(name),
            ri_return1: Some(RangeImage {
                range_image_compressed: Some(matrix(range_image(200, 600, 0.03, 20.0, rng), [200, 600, 4])),
                range_image_pose_compressed: None,
                segmentation_label_compressed: None,
            }),
            ri_return2: None,
        });
        calibrations.push(LaserCalibration {
            name: Some(name),
            beam_inclinations: Vec::new(),
            beam_inclination_min: Some(-FRAC_PI_2),
            beam_inclination_max: Some(0.52),
            extrinsic: Some(transform(yaw, [0.0, 0.0, 1.0])),
        });
    }
    Frame {
        context: Some(Context {
            name: Some("bench".into()),
            laser_calibrations: calibrations,
        }),
        timestamp_micros: Some(1_600_000_000_000_000 + k as i64 * 100_000),
        pose: Some(transform(0.1 * k as f64, [k as f64, 0.0, 0.0])),
        lasers,
        laser_labels: Vec::new(),
    }
}

/// The numpy peer's frames per second on `segment`.
fn numpy_peer(segment: &std::path::Path) -> std::result::Result<f64, String> {
    let v = super::python_peer("waymo_points.py", &[segment.as_os_str(), "--time".as_ref()])?;
    match (v["frames"].as_f64(), v["seconds"].as_f64()) {
        (Some(frames), Some(seconds)) if seconds > 0.0 => Ok(frames / seconds),
        _ => Err(format!("waymo_points.py: no frames or seconds in {v}")),
    }
}

/// Write `frames` simulated frames as a segment and convert it.
pub fn run(frames: usize) -> Result<WaymoFigures> {
    let dir = std::env::temp_dir().join(format!("lidarflow-bench-waymo-{}", std::process::id()));
    std::fs::create_dir_all(&dir).map_err(|e| lidarflow::Error::file(&dir, e))?;
    let segment = dir.join("segment.tfrecord");
    let mut rng = Rng::new(7, 0);
    let mut bytes = Vec::new();
    for k in 0..frames {
        write_record(&mut bytes, &frame(k as u64, &mut rng).encode_to_vec());
    }
    std::fs::write(&segment, &bytes).map_err(|e| lidarflow::Error::file(&segment, e))?;
    let classes = lidarflow::ClassTable::default();
    let t0 = Instant::now();
    let mut records = TfRecordReader::open(&segment)?;
    let mut decoded = 0usize;
    while let Some(data) = records.next_record()? {
        let msg = decode_frame(&data, &segment, decoded as u64)?;
        std::hint::black_box(to_frame(&msg, decoded as u64, &WaymoOptions::default(), &classes)?);
        decoded += 1;
    }
    let decode_frames_per_s = decoded as f64 / t0.elapsed().as_secs_f64();
    let out = dir.join("segment.mcap");
    let t0 = Instant::now();
    let report = convert_segment(&segment, &out, &WaymoOptions::default(), || {})?;
    let wall = t0.elapsed().as_secs_f64();
    let points = lidarflow::io::mcap_reader::McapReader::open(&out, Default::default())?
        .next_frame()?
        .map_or(0, |f| f.len());
    let peer_frames_per_s = numpy_peer(&segment);
    let log_bytes = std::fs::metadata(&out)
        .map_err(|e| lidarflow::Error::file(&out, e))?
        .len();
    let _ = std::fs::remove_dir_all(&dir);
    Ok(WaymoFigures {
        frames: report.frames,
        points_per_frame: points as f64,
        frames_per_s: report.frames as f64 / wall,
        decode_frames_per_s,
        peer_frames_per_s,
        log_bytes_per_frame: log_bytes as f64 / report.frames.max(1) as f64,
        threads: rayon::current_num_threads(),
    })
}
