//! `lidarflow convert kitti DIR --out LOG.mcap`: KITTI sweeps, boxes and
//! SemanticKITTI labels into a drive log.
//!
//! Layouts: the object benchmark (`velodyne/`, `label_2/`, `calib/`), raw
//! drives (`velodyne_points/data/` with `velodyne_points/timestamps.txt`),
//! odometry / SemanticKITTI sequences (`sequences/NN/velodyne/`, `labels/`,
//! `times.txt`), or a folder of `.bin` files.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::error::{Error, Result};
use crate::frame::{Box3, ClassTable, Ecosystem, Frame, GroundTruth, PointCloud};
use crate::io::drive_log::DriveLogWriter;
use crate::rng::Rng;
use crate::weak_labels::{sample_weak_labels, LabelCount};

/// Stamps of frames without timestamps: 10 Hz from the KITTI raw recordings' first day (2011-09-26).
const KITTI_EPOCH_NS: u64 = 1_317_000_000_000_000_000;

/// The points of `cloud` that are returns, and their indices: sweeps in the
/// KITTI layout from some sensors pad missing returns with (0, 0, 0).
pub fn without_no_returns(cloud: &PointCloud) -> (PointCloud, Vec<usize>) {
    let kept: Vec<usize> = (0..cloud.len())
        .filter(|&i| cloud.x[i] != 0.0 || cloud.y[i] != 0.0 || cloud.z[i] != 0.0)
        .collect();
    let mut out = PointCloud::with_capacity(kept.len());
    for &i in &kept {
        out.push(cloud.x[i], cloud.y[i], cloud.z[i], cloud.intensity[i]);
    }
    (out, kept)
}

/// Read a velodyne sweep: float32 x, y, z, reflectance.
pub fn read_velodyne(path: &Path) -> Result<PointCloud> {
    let bytes = std::fs::read(path).map_err(|e| Error::file(path, e))?;
    if bytes.len() % 16 != 0 {
        return Err(Error::Decode(format!(
            "{}: {} bytes is not a multiple of 16 (float32 x, y, z, reflectance)",
            path.display(),
            bytes.len()
        )));
    }
    let mut cloud = PointCloud::with_capacity(bytes.len() / 16);
    for p in bytes.chunks_exact(16) {
        let v = |k: usize| f32::from_le_bytes(p[4 * k..4 * k + 4].try_into().unwrap());
        cloud.push(v(0), v(1), v(2), v(3));
    }
    Ok(cloud)
}

/// A rigid map from the LiDAR frame to the rectified camera frame: `rect = R·velo + t`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VeloToRect {
    /// Rotation (row-major).
    pub r: [[f64; 3]; 3],
    /// Translation.
    pub t: [f64; 3],
}

impl VeloToRect {
    /// From `calib/*.txt`: `R0_rect` (3×3, identity when absent) and `Tr_velo_to_cam` (3×4).
    pub fn from_calib(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| Error::file(path, e))?;
        let mut r0 = None;
        let mut tr = None;
        for (n, line) in text.lines().enumerate() {
            let Some((key, values)) = line.split_once(':') else {
                continue;
            };
            let parse = |count: usize| -> Result<Vec<f64>> {
                let v: Vec<f64> = values
                    .split_whitespace()
                    .map(str::parse)
                    .collect::<std::result::Result<_, _>>()
                    .map_err(|_| Error::Decode(format!("{}:{}: {key}: not numbers", path.display(), n + 1)))?;
                if v.len() != count {
                    return Err(Error::Decode(format!(
                        "{}:{}: {key} has {} values, expected {count}",
                        path.display(),
                        n + 1,
                        v.len()
                    )));
                }
                Ok(v)
            };
            match key.trim() {
                "R0_rect" | "R_rect" => r0 = Some(parse(9)?),
                "Tr_velo_to_cam" | "Tr_velo_cam" => tr = Some(parse(12)?),
                _ => {}
            }
        }
        let tr = tr.ok_or_else(|| Error::Decode(format!("{}: no Tr_velo_to_cam", path.display())))?;
        let r0 = r0.unwrap_or_else(|| vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]);
        let mut r = [[0.0; 3]; 3];
        let mut t = [0.0; 3];
        for i in 0..3 {
            for j in 0..3 {
                r[i][j] = (0..3).map(|k| r0[3 * i + k] * tr[4 * k + j]).sum();
            }
            t[i] = (0..3).map(|k| r0[3 * i + k] * tr[4 * k + 3]).sum();
        }
        Ok(Self { r, t })
    }

    /// A rectified-camera point in the LiDAR frame.
    pub fn rect_to_velo(&self, p: [f64; 3]) -> [f64; 3] {
        let d = [p[0] - self.t[0], p[1] - self.t[1], p[2] - self.t[2]];
        // R is a rotation: its inverse is its transpose.
        std::array::from_fn(|j| (0..3).map(|i| self.r[i][j] * d[i]).sum())
    }

    /// A rectified-camera direction in the LiDAR frame.
    pub fn rect_dir_to_velo(&self, d: [f64; 3]) -> [f64; 3] {
        std::array::from_fn(|j| (0..3).map(|i| self.r[i][j] * d[i]).sum())
    }
}

/// Boxes of a `label_2` file in the LiDAR frame, and its `DontCare` regions.
pub fn read_label2(path: &Path, calib: &VeloToRect, classes: &ClassTable) -> Result<(Vec<Box3>, Vec<Box3>)> {
    let text = std::fs::read_to_string(path).map_err(|e| Error::file(path, e))?;
    let (mut boxes, mut ignore) = (Vec::new(), Vec::new());
    for (n, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let fields: Vec<&str> = line.split_whitespace().collect();
        if fields.len() != 15 && fields.len() != 16 {
            return Err(Error::Decode(format!(
                "{}:{}: {} fields, expected 15 (type, truncated, occluded, alpha, bbox ×4, h w l, x y z, ry)",
                path.display(),
                n + 1,
                fields.len()
            )));
        }
        let num = |i: usize| {
            fields[i].parse::<f64>().map_err(|_| {
                Error::Decode(format!(
                    "{}:{}: field {} '{}' is not a number",
                    path.display(),
                    n + 1,
                    i + 1,
                    fields[i]
                ))
            })
        };
        let (h, w, l) = (num(8)?, num(9)?, num(10)?);
        let (x, y, z, ry) = (num(11)?, num(12)?, num(13)?, num(14)?);
        // Bottom centre in the camera frame (y points down) → box centre → LiDAR frame.
        let c = calib.rect_to_velo([x, y - h / 2.0, z]);
        let heading = calib.rect_dir_to_velo([ry.cos(), 0.0, -ry.sin()]);
        let class = match fields[0] {
            "Car" | "Van" => classes.id("car"),
            "Truck" => classes.id("truck"),
            "Pedestrian" | "Person_sitting" => classes.id("person"),
            "Cyclist" => classes.id("bicyclist"),
            "Tram" | "Misc" => classes.id("other-vehicle"),
            "DontCare" => None,
            other => {
                return Err(Error::Decode(format!(
                    "{}:{}: unknown object type '{other}'",
                    path.display(),
                    n + 1
                )))
            }
        };
        let b = Box3 {
            center: c.map(|v| v as f32),
            size: [l as f32, w as f32, h as f32],
            yaw: heading[1].atan2(heading[0]) as f32,
            class: class.unwrap_or(0),
            score: 1.0,
            instance: boxes.len() as u32 + 1,
        };
        match fields[0] {
            // DontCare lines carry 3D values only sometimes (-1000 marks "none").
            "DontCare" if x > -999.0 && h > 0.0 => ignore.push(Box3 { instance: 0, ..b }),
            "DontCare" => {}
            _ => boxes.push(b),
        }
    }
    Ok((boxes, ignore))
}

/// SemanticKITTI's raw label ids mapped onto the class table ("learning map").
pub fn semantic_kitti_class(raw: u16, classes: &ClassTable) -> u16 {
    let name = match raw {
        10 | 252 => "car",
        11 => "bicycle",
        15 => "motorcycle",
        18 | 258 => "truck",
        13 | 16 | 20 | 256 | 257 | 259 => "other-vehicle",
        30 | 254 => "person",
        31 | 253 => "bicyclist",
        32 | 255 => "motorcyclist",
        40 | 60 => "road",
        44 => "parking",
        48 => "sidewalk",
        49 => "other-ground",
        50 => "building",
        51 => "fence",
        70 => "vegetation",
        71 => "trunk",
        72 => "terrain",
        80 => "pole",
        81 => "traffic-sign",
        _ => return 0,
    };
    classes.id(name).unwrap_or(0)
}

/// Read a SemanticKITTI `.label` (u32 per point: low 16 bits class, high 16 instance).
pub fn read_semantic_labels(path: &Path, points: usize, classes: &ClassTable) -> Result<(Vec<u16>, Vec<u32>)> {
    let bytes = std::fs::read(path).map_err(|e| Error::file(path, e))?;
    if bytes.len() != points * 4 {
        return Err(Error::Decode(format!(
            "{}: {} labels for {points} points",
            path.display(),
            bytes.len() / 4
        )));
    }
    let mut semantic = Vec::with_capacity(points);
    let mut instance = Vec::with_capacity(points);
    for v in bytes.chunks_exact(4).map(|b| u32::from_le_bytes(b.try_into().unwrap())) {
        let class = semantic_kitti_class((v & 0xffff) as u16, classes);
        let id = v >> 16;
        semantic.push(class);
        // Instance ids are per class in SemanticKITTI; prefix the class to keep them apart.
        instance.push(if classes.is_thing(class) && id != 0 {
            (class as u32) << 16 | id
        } else {
            0
        });
    }
    Ok((semantic, instance))
}

/// Where a dataset's files are.
struct Layout {
    bins: Vec<PathBuf>,
    stamps: Option<Vec<u64>>,
}

/// Parse `YYYY-MM-DD HH:MM:SS.fffffffff` (raw `timestamps.txt`) to ns since the epoch.
fn parse_datetime(s: &str) -> Option<u64> {
    let (date, time) = s.trim().split_once(' ')?;
    let d: Vec<i64> = date.split('-').map(|v| v.parse().ok()).collect::<Option<_>>()?;
    let (hms, frac) = time.split_once('.').unwrap_or((time, "0"));
    let t: Vec<i64> = hms.split(':').map(|v| v.parse().ok()).collect::<Option<_>>()?;
    let (y, m, day) = (d[0], d[1], d[2]);
    // Days from the civil date (Howard Hinnant's algorithm).
    let y2 = if m <= 2 { y - 1 } else { y };
    let era = y2.div_euclid(400);
    let yoe = y2 - era * 400;
    let doy = (153 * (m + if m > 2 { -3 } else { 9 }) + 2) / 5 + day - 1;
    let days = era * 146_097 + yoe * 365 + yoe / 4 - yoe / 100 + doy - 719_468;
    let nanos: u64 = format!("{frac:0<9}")[..9].parse().ok()?;
    Some(((days * 86_400 + t[0] * 3600 + t[1] * 60 + t[2]) as u64) * 1_000_000_000 + nanos)
}

fn find_layout(dir: &Path) -> Result<Layout> {
    let read_lines = |p: &Path| std::fs::read_to_string(p).map(|t| t.lines().map(str::to_string).collect::<Vec<_>>());
    if dir.join("velodyne_points/data").is_dir() {
        let stamps_file = dir.join("velodyne_points/timestamps.txt");
        let stamps = match read_lines(&stamps_file) {
            Ok(lines) => Some(
                lines
                    .iter()
                    .enumerate()
                    .map(|(n, l)| {
                        parse_datetime(l).ok_or_else(|| {
                            Error::Decode(format!("{}:{}: bad timestamp '{l}'", stamps_file.display(), n + 1))
                        })
                    })
                    .collect::<Result<Vec<_>>>()?,
            ),
            Err(_) => None,
        };
        return Ok(Layout {
            bins: crate::io::files_with_extension(&dir.join("velodyne_points/data"), "bin")?,
            stamps,
        });
    }
    let velodyne = if dir.join("velodyne").is_dir() {
        dir.join("velodyne")
    } else if let Some(seqs) = sequences_of(dir)? {
        // One log holds one sequence: `convert_all` converts every one.
        let (name, first) = seqs
            .into_iter()
            .next()
            .ok_or_else(|| Error::Decode(format!("{}: no sequences/NN/velodyne", dir.display())))?;
        tracing::info!("converting sequence {name}");
        first.join("velodyne")
    } else {
        dir.to_path_buf()
    };
    let times_file = velodyne.parent().map(|p| p.join("times.txt"));
    let stamps = times_file.as_deref().and_then(|p| read_lines(p).ok()).map(|lines| {
        lines
            .iter()
            .filter_map(|l| l.trim().parse::<f64>().ok())
            .map(|s| KITTI_EPOCH_NS + (s * 1e9) as u64)
            .collect()
    });
    let bins = crate::io::files_with_extension(&velodyne, "bin")?;
    if bins.is_empty() {
        return Err(Error::Decode(format!("{}: no velodyne .bin files (looked in velodyne/, velodyne_points/data/, sequences/NN/velodyne/ and the folder itself)", dir.display())));
    }
    Ok(Layout { bins, stamps })
}

pub use super::ConvertReport;

/// The sequences of an odometry / SemanticKITTI root (`sequences/NN/velodyne`),
/// by name in order; `None` when `dir` is not such a root.
pub fn sequences_of(dir: &Path) -> Result<Option<Vec<(String, PathBuf)>>> {
    if !dir.join("sequences").is_dir() || dir.join("velodyne").is_dir() {
        return Ok(None);
    }
    let root = dir.join("sequences");
    let mut seqs: Vec<(String, PathBuf)> = std::fs::read_dir(&root)
        .map_err(|e| Error::file(&root, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.join("velodyne").is_dir())
        .map(|p| (p.file_name().unwrap_or_default().to_string_lossy().into_owned(), p))
        .collect();
    seqs.sort();
    Ok(Some(seqs))
}

/// Convert a KITTI folder: a SemanticKITTI root gives one drive log per
/// sequence (all, or those named in `chosen`), written as `OUT-NN.mcap` next to
/// `out` when there are several and as `out` when there is one; any other
/// layout gives `out`. Returns each log with its report.
pub fn convert_all(
    dir: &Path,
    out: &Path,
    labels: LabelCount,
    seed: u64,
    chosen: Option<&[String]>,
) -> Result<Vec<(PathBuf, ConvertReport)>> {
    let Some(mut seqs) = sequences_of(dir)? else {
        if chosen.is_some() {
            return Err(Error::msg(format!(
                "{}: --sequences needs a SemanticKITTI root (sequences/NN/velodyne)",
                dir.display()
            )));
        }
        return Ok(vec![(out.to_path_buf(), convert(dir, out, labels, seed)?)]);
    };
    if let Some(chosen) = chosen {
        if let Some(missing) = chosen.iter().find(|c| !seqs.iter().any(|(name, _)| name == *c)) {
            let names: Vec<&str> = seqs.iter().map(|(n, _)| n.as_str()).collect();
            return Err(Error::msg(format!(
                "{}: no sequence {missing} (sequences: {})",
                dir.display(),
                names.join(", ")
            )));
        }
        seqs.retain(|(name, _)| chosen.contains(name));
    }
    if seqs.is_empty() {
        return Err(Error::Decode(format!("{}: no sequences/NN/velodyne", dir.display())));
    }
    let several = seqs.len() > 1;
    let mut logs = Vec::new();
    for (name, seq) in &seqs {
        let target = super::part_log(out, name, several);
        tracing::info!("converting sequence {name} to {}", target.display());
        let report = convert(seq, &target, labels, seed)?;
        logs.push((target, report));
    }
    Ok(logs)
}

/// Convert one KITTI folder (one drive, one sequence, or a folder of sweeps) to a drive log.
pub fn convert(dir: &Path, out: &Path, labels: LabelCount, seed: u64) -> Result<ConvertReport> {
    let classes = Arc::new(ClassTable::default());
    let layout = find_layout(dir)?;
    let mut writer = DriveLogWriter::create(out, "/kitti", classes.clone())?;
    let mut report = ConvertReport::default();
    if layout.stamps.is_none() {
        let w = format!(
            "{}: no times.txt (or velodyne_points/timestamps.txt); frames stamped at 10 Hz",
            dir.display()
        );
        tracing::warn!("{w}");
        report.warnings.push(w);
    }
    let result = (|| -> Result<()> {
        for (k, bin) in layout.bins.iter().enumerate() {
            let stem = bin.file_stem().unwrap_or_default().to_string_lossy().into_owned();
            let root = bin.parent().and_then(Path::parent).unwrap_or(dir);
            let points = read_velodyne(bin)?;
            let n = points.len();
            let stamp = layout
                .stamps
                .as_ref()
                .and_then(|s| s.get(k).copied())
                .unwrap_or(KITTI_EPOCH_NS + k as u64 * 100_000_000);
            let mut frame = Frame::new(k as u64, stamp, "velo_link", points);
            frame.topic = "/kitti/velo/pointcloud".into();
            frame.ecosystem = Ecosystem::Ros2;
            let mut truth = GroundTruth::default();
            let mut has_truth = false;
            let label2 = root.join("label_2").join(format!("{stem}.txt"));
            let calib = root.join("calib").join(format!("{stem}.txt"));
            if root.join("label_2").is_dir() {
                match (label2.exists(), calib.exists()) {
                    (true, true) => {
                        let (boxes, ignore) = read_label2(&label2, &VeloToRect::from_calib(&calib)?, &classes)?;
                        truth.boxes = boxes;
                        truth.ignore = ignore;
                        has_truth = true;
                        report.with_boxes += 1;
                    }
                    (l, _) => {
                        let missing = if !l {
                            label2.display().to_string()
                        } else {
                            calib.display().to_string()
                        };
                        let w = format!("{}: no {missing}; frame {k} converted without boxes", bin.display());
                        tracing::warn!("{w}");
                        report.warnings.push(w);
                    }
                }
            }
            let label = root.join("labels").join(format!("{stem}.label"));
            if root.join("labels").is_dir() {
                if label.exists() {
                    let (semantic, instance) = read_semantic_labels(&label, n, &classes)?;
                    let count = labels.of(n);
                    frame.weak_labels = sample_weak_labels(&semantic, count, &mut Rng::new(seed, k as u64));
                    truth.semantic = Some(semantic);
                    truth.instance = Some(instance);
                    has_truth = true;
                    report.with_labels += 1;
                } else {
                    let w = format!(
                        "{}: no {}; frame {k} converted without point labels",
                        bin.display(),
                        label.display()
                    );
                    tracing::warn!("{w}");
                    report.warnings.push(w);
                }
            }
            frame.truth = has_truth.then_some(truth);
            writer.write(&frame)?;
            report.frames += 1;
        }
        Ok(())
    })();
    // The log is finished whatever happened, so what was converted is kept.
    let finished = writer.finish();
    result?;
    finished?;
    Ok(report)
}
