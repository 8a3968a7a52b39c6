//! `rerun-sink`: frames logged to Rerun, as a `.rrd` file, a spawned viewer or
//! a running one.
//!
//! Entities: `world` carries the class table as a static AnnotationContext and
//! `world/ego` the ego pose; under `world/ego/lidar`: `points` (coloured by
//! semantic class id), `clusters`, `segments` (the merge's), `instances` and `boxes`; the ground truth
//! under `world/ego/truth`. Timelines: `frame` (sequence number) and
//! `sensor_time` (the header stamp). The SDK keeps time per thread; this
//! sink's own thread sets it.
//!
//! Which of them are logged is the `layers` parameter ([`Layer`]). Rerun draws
//! an entity from its own positions, so each point layer costs a copy of the
//! cloud's positions (12 bytes a point): the default logs them once (the
//! prediction), and the others only when asked for.
//!
//! Boxes scoring under `min_box_score` are not drawn: most low-scored boxes
//! are guesses (far fragments, candidates), and drawn they hide the surer ones.
//! The MCAP sink keeps every box.

use std::path::PathBuf;
use std::sync::Arc;

use rerun::{AnnotationContext, Boxes3D, Points3D, RecordingStream, Rgba32, Transform3D};

use super::{OpSpec, ParamDefault, ParamKind, ParamSpec};
use crate::error::{Error, Result};
use crate::frame::{Box3, ClassTable, Frame};
use crate::runtime::{NodeBody, Role, Sink};

pub(super) const SPEC: OpSpec = OpSpec {
    name: "rerun-sink",
    role: Role::Sink,
    summary: "Logs frames to Rerun: points by class, predicted and truth boxes, ego pose, and on request clusters, segments, instances and truth points (`layers`); timelines frame and sensor_time. Set exactly one of save, spawn, connect.",
    params: &[
        ParamSpec { name: "save", kind: ParamKind::Path, default: ParamDefault::Value("\"\""), doc: "write a .rrd file (open it with `rerun FILE.rrd`)" },
        ParamSpec { name: "spawn", kind: ParamKind::Bool, default: ParamDefault::Value("false"), doc: "start a Rerun viewer (needs `rerun` on PATH) and stream to it" },
        ParamSpec { name: "connect", kind: ParamKind::Str, default: ParamDefault::Value("\"\""), doc: "stream to a running viewer, e.g. rerun+http://127.0.0.1:9876/proxy" },
        ParamSpec { name: "application", kind: ParamKind::Str, default: ParamDefault::Value("\"lidarflow\""), doc: "application id of the recording" },
        ParamSpec { name: "display_voxel", kind: ParamKind::Float { min: 0.0, max: 10.0 }, default: ParamDefault::Value("0.05"), doc: "show one point per cube of this edge, metres (the first in it, with its own labels; the MCAP keeps every point), 0 = every point" },
        ParamSpec { name: "min_box_score", kind: ParamKind::Float { min: 0.0, max: 1.0 }, default: ParamDefault::Value("0.1"), doc: "draw only the predicted boxes scoring at least this (the MCAP keeps every box; truth boxes are always drawn), 0 = every box" },
        ParamSpec { name: "layers", kind: ParamKind::StrList, default: ParamDefault::Value("[\"prediction\", \"boxes\", \"truth_boxes\"]"), doc: "what to log: prediction, boxes, truth_boxes, clusters, segments, instances, truth_points (each point layer is another copy of the positions)" },
    ],
    replicable: false,
    build: |p, ctx| {
        let target = match (p.str("save"), p.bool("spawn"), p.str("connect")) {
            (path, false, "") if !path.is_empty() => RerunTarget::Save(PathBuf::from(path)),
            ("", true, "") => RerunTarget::Spawn,
            ("", false, url) if !url.is_empty() => RerunTarget::Connect(url.to_string()),
            _ => return Err(Error::msg("set exactly one of save, spawn and connect")),
        };
        let layers = p
            .str_list("layers")
            .iter()
            .map(|name| Layer::from_name(name))
            .collect::<Result<Vec<_>>>()?;
        let sink = RerunSink::create(p.str("application"), target, ctx.classes.clone())?
            .with_layers(&layers)
            .with_display_voxel(p.float("display_voxel") as f32)
            .with_min_box_score(p.float("min_box_score") as f32);
        Ok(NodeBody::Sink(Box::new(sink)))
    },
};

/// One thing the sink can log, shown or hidden in the viewer as an entity.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Layer {
    /// `world/ego/lidar/points`: the cloud by predicted class.
    Prediction,
    /// `world/ego/lidar/boxes`: the detected boxes with class and score.
    Boxes,
    /// `world/ego/truth/boxes`: the truth boxes, when the frame has truth.
    TruthBoxes,
    /// `world/ego/lidar/clusters`: region-expansion clusters, a colour each.
    Clusters,
    /// `world/ego/lidar/segments`: merged segments, a colour each.
    Segments,
    /// `world/ego/lidar/instances`: the points of instances, a colour each.
    Instances,
    /// `world/ego/truth/points`: the cloud by truth class.
    TruthPoints,
}

impl Layer {
    /// Every layer with its name in the `layers` parameter.
    pub const ALL: [(&'static str, Layer); 7] = [
        ("prediction", Layer::Prediction),
        ("boxes", Layer::Boxes),
        ("truth_boxes", Layer::TruthBoxes),
        ("clusters", Layer::Clusters),
        ("segments", Layer::Segments),
        ("instances", Layer::Instances),
        ("truth_points", Layer::TruthPoints),
    ];

    /// What the sink logs unless told: one copy of the positions.
    pub const DEFAULT: [Layer; 3] = [Layer::Prediction, Layer::Boxes, Layer::TruthBoxes];

    /// The layer called `name`.
    pub fn from_name(name: &str) -> Result<Self> {
        Self::ALL.iter().find(|(n, _)| *n == name).map(|(_, l)| *l).ok_or_else(|| {
            let known: Vec<&str> = Self::ALL.iter().map(|(n, _)| *n).collect();
            Error::msg(format!("unknown layer '{name}' (layers: {})", known.join(", ")))
        })
    }
}

/// Edge of the display voxel unless told, metres: below a 64-beam sensor's
/// point spacing beyond a few metres (so far points all stay), it thins the
/// dense near field, where the viewer's 3 cm splats overlap anyway. It keeps
/// the demo's 50 frames at 54 MB instead of 75 MB.
pub const DEFAULT_DISPLAY_VOXEL: f32 = 0.05;

/// Score under which predicted boxes are not drawn unless told. On simulated
/// seed 100 (shipped model, `replay.toml`) 2 % of the boxes under 0.1 lie on a
/// truth box (BEV IoU 0.5) against 8 % of those from 0.1 to 0.2 and 90 % from
/// 0.4; the floor hides three boxes in four, 11 % of the true ones among them.
pub const DEFAULT_MIN_BOX_SCORE: f32 = 0.1;

/// Where the recording goes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RerunTarget {
    /// A `.rrd` file.
    Save(PathBuf),
    /// A viewer started for this run.
    Spawn,
    /// A running viewer at this URL.
    Connect(String),
}

/// Logs frames to Rerun; see the module docs.
pub struct RerunSink {
    rec: Option<RecordingStream>,
    target: RerunTarget,
    classes: Arc<ClassTable>,
    layers: Vec<Layer>,
    display_voxel: f32,
    min_box_score: f32,
    frames: u64,
}

fn rerun_err(what: &str, e: impl std::fmt::Display) -> Error {
    Error::msg(format!("rerun: {what}: {e}"))
}

/// [`crate::rng::id_colour`] as Rerun takes it.
fn id_colour(id: u32) -> Rgba32 {
    let [r, g, b] = crate::rng::id_colour(id);
    Rgba32::from_rgb(r, g, b)
}

fn log_boxes(rec: &RecordingStream, path: &str, boxes: &[Box3], classes: &ClassTable) -> Result<()> {
    let centers: Vec<[f32; 3]> = boxes.iter().map(|b| b.center).collect();
    let halves: Vec<[f32; 3]> = boxes.iter().map(|b| b.size.map(|s| s / 2.0)).collect();
    let quats: Vec<rerun::Quaternion> = boxes
        .iter()
        .map(|b| {
            let h = b.yaw / 2.0;
            rerun::Quaternion::from_xyzw([0.0, 0.0, h.sin(), h.cos()])
        })
        .collect();
    let labels: Vec<String> = boxes
        .iter()
        .map(|b| {
            format!(
                "{} {} ({:.2})",
                classes.get(b.class).map_or("?", |c| c.name.as_str()),
                b.instance,
                b.score
            )
        })
        .collect();
    let class_ids: Vec<u16> = boxes.iter().map(|b| b.class).collect();
    let archetype = Boxes3D::from_centers_and_half_sizes(centers, halves)
        .with_quaternions(quats)
        .with_labels(labels)
        .with_class_ids(class_ids);
    rec.log(path, &archetype).map_err(|e| rerun_err(path, e))
}

impl RerunSink {
    /// Open the recording and log the class table.
    pub fn create(application: &str, target: RerunTarget, classes: Arc<ClassTable>) -> Result<Self> {
        let app = rerun::external::re_log_types::ApplicationId::try_new(application)
            .map_err(|e| rerun_err("application id", e))?;
        let builder = rerun::RecordingStreamBuilder::new(app);
        let rec = match &target {
            RerunTarget::Save(path) => {
                if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
                    std::fs::create_dir_all(dir).map_err(|e| Error::file(dir, e))?;
                }
                builder
                    .save(path)
                    .map_err(|e| rerun_err(&path.display().to_string(), e))?
            }
            RerunTarget::Spawn => builder.spawn().map_err(|e| rerun_err("spawning the viewer", e))?,
            RerunTarget::Connect(url) => builder.connect_grpc_opts(url.clone()).map_err(|e| rerun_err(url, e))?,
        };
        let context: Vec<(u16, &str, Rgba32)> = classes
            .iter()
            .map(|c| {
                (
                    c.id,
                    c.name.as_str(),
                    Rgba32::from_rgb(c.color[0], c.color[1], c.color[2]),
                )
            })
            .collect();
        rec.log_static("world", &AnnotationContext::new(context))
            .map_err(|e| rerun_err("world", e))?;
        Ok(Self {
            rec: Some(rec),
            target,
            classes,
            layers: Layer::DEFAULT.to_vec(),
            display_voxel: DEFAULT_DISPLAY_VOXEL,
            min_box_score: DEFAULT_MIN_BOX_SCORE,
            frames: 0,
        })
    }

    /// Log these layers instead of [`Layer::DEFAULT`].
    pub fn with_layers(mut self, layers: &[Layer]) -> Self {
        self.layers = layers.to_vec();
        self
    }

    /// Show one point per cube of `size` metres (the first point in it, with
    /// its own labels) instead of every point; 0 shows every point.
    pub fn with_display_voxel(mut self, size: f32) -> Self {
        self.display_voxel = size.max(0.0);
        self
    }

    /// Draw only the predicted boxes scoring at least `score` instead of
    /// [`DEFAULT_MIN_BOX_SCORE`]; 0 draws every box.
    pub fn with_min_box_score(mut self, score: f32) -> Self {
        self.min_box_score = score.max(0.0);
        self
    }

    fn logs(&self, layer: Layer) -> bool {
        self.layers.contains(&layer)
    }

    fn log_frame(&self, rec: &RecordingStream, frame: &Frame, classes: &ClassTable) -> Result<()> {
        rec.set_time_sequence("frame", frame.seq as i64);
        rec.set_timestamp_nanos_since_epoch("sensor_time", frame.stamp_ns as i64);
        if let Some(pose) = frame.ego_pose {
            let t = pose.translation.map(|v| v as f32);
            let q = rerun::Quaternion::from_xyzw(pose.rotation.map(|v| v as f32));
            rec.log("world/ego", &Transform3D::from_translation_rotation(t, q))
                .map_err(|e| rerun_err("world/ego", e))?;
        }
        let p = &frame.points;
        // The points the viewer gets: every one, or one per display voxel (a real point, with its own labels).
        let shown: Vec<usize> = if self.display_voxel > 0.0 {
            let (group, groups) = crate::filter::voxel::voxel_of(p, self.display_voxel);
            let mut first = vec![usize::MAX; groups];
            for (i, &g) in group.iter().enumerate() {
                first[g as usize] = first[g as usize].min(i);
            }
            first
        } else {
            (0..p.len()).collect()
        };
        let positions: Vec<[f32; 3]> = shown.iter().map(|&i| p.position(i)).collect();
        let pick = |column: &[u32]| -> Vec<u32> { shown.iter().map(|&i| column[i]).collect() };
        let a = &frame.annotations;
        let log_points = |path: &str, points: Points3D| rec.log(path, &points).map_err(|e| rerun_err(path, e));
        if self.logs(Layer::Prediction) {
            let mut points = Points3D::new(positions.iter().copied()).with_radii([0.03f32]);
            if let Some(semantic) = &a.semantic {
                points = points.with_class_ids(shown.iter().map(|&i| semantic[i]));
            }
            log_points("world/ego/lidar/points", points)?;
        }
        // Clusters and merged segments: each id its own colour.
        for (layer, path, ids) in [
            (Layer::Clusters, "world/ego/lidar/clusters", &a.cluster),
            (Layer::Segments, "world/ego/lidar/segments", &a.segment),
        ] {
            if let Some(ids) = ids.as_ref().filter(|_| self.logs(layer)) {
                let coloured = Points3D::new(positions.iter().copied())
                    .with_radii([0.03f32])
                    .with_colors(pick(ids).into_iter().map(id_colour));
                log_points(path, coloured)?;
            }
        }
        if let Some(instance) = a.instance.as_ref().filter(|_| self.logs(Layer::Instances)) {
            let members: Vec<usize> = shown.iter().copied().filter(|&i| instance[i] != 0).collect();
            let inst = Points3D::new(members.iter().map(|&i| p.position(i)))
                .with_radii([0.04f32])
                .with_colors(members.iter().map(|&i| id_colour(instance[i])));
            log_points("world/ego/lidar/instances", inst)?;
        }
        if self.logs(Layer::Boxes) {
            let drawn: Vec<Box3> = a
                .boxes
                .iter()
                .filter(|b| b.score >= self.min_box_score)
                .copied()
                .collect();
            log_boxes(rec, "world/ego/lidar/boxes", &drawn, classes)?;
        }
        if let Some(truth) = &frame.truth {
            if let Some(semantic) = truth.semantic.as_ref().filter(|_| self.logs(Layer::TruthPoints)) {
                let t = Points3D::new(positions.iter().copied())
                    .with_radii([0.03f32])
                    .with_class_ids(shown.iter().map(|&i| semantic[i]));
                log_points("world/ego/truth/points", t)?;
            }
            if self.logs(Layer::TruthBoxes) {
                log_boxes(rec, "world/ego/truth/boxes", &truth.boxes, classes)?;
            }
        }
        Ok(())
    }
}

impl Sink for RerunSink {
    fn write(&mut self, frame: &Frame) -> Result<()> {
        let rec = self.rec.as_ref().expect("open until finish");
        self.log_frame(rec, frame, &self.classes)?;
        self.frames += 1;
        Ok(())
    }

    fn finish(&mut self) -> Result<()> {
        if let Some(rec) = self.rec.take() {
            rec.flush_blocking().map_err(|e| rerun_err("flush", e))?;
            tracing::info!("rerun: {} frames logged to {:?}", self.frames, self.target);
        }
        Ok(())
    }

    fn outputs(&self) -> Vec<PathBuf> {
        match &self.target {
            RerunTarget::Save(path) => vec![path.clone()],
            _ => Vec::new(),
        }
    }
}
