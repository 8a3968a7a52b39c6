//! `rerun-sink`: frames logged to Rerun, as a `.rrd` file, a spawned viewer or
//! a running one.
//!
//! Entities: `world` carries the class table as a static AnnotationContext and
//! `world/ego` the ego pose; under `world/ego/lidar`: `points` (coloured by
//! semantic class id), `clusters`, `segments` (the merge's), `instances` and `boxes`; the ground truth
//! under `world/ego/truth`. Timelines: `frame` (sequence number) and
//! `sensor_time` (the header stamp). The SDK keeps time per thread; this
//! sink's own thread sets it.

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
    summary: "Logs frames to Rerun: points by class, clusters, segments, instances, predicted and truth boxes, ego pose; timelines frame and sensor_time. Set exactly one of save, spawn, connect.",
    params: &[
        ParamSpec { name: "save", kind: ParamKind::Path, default: ParamDefault::Value("\"\""), doc: "write a .rrd file (open it with `rerun FILE.rrd`)" },
        ParamSpec { name: "spawn", kind: ParamKind::Bool, default: ParamDefault::Value("false"), doc: "start a Rerun viewer (needs `rerun` on PATH) and stream to it" },
        ParamSpec { name: "connect", kind: ParamKind::Str, default: ParamDefault::Value("\"\""), doc: "stream to a running viewer, e.g. rerun+http://127.0.0.1:9876/proxy" },
        ParamSpec { name: "application", kind: ParamKind::Str, default: ParamDefault::Value("\"lidarflow\""), doc: "application id of the recording" },
    ],
    replicable: false,
    build: |p, ctx| {
        let target = match (p.str("save"), p.bool("spawn"), p.str("connect")) {
            (path, false, "") if !path.is_empty() => RerunTarget::Save(PathBuf::from(path)),
            ("", true, "") => RerunTarget::Spawn,
            ("", false, url) if !url.is_empty() => RerunTarget::Connect(url.to_string()),
            _ => return Err(Error::msg("set exactly one of save, spawn and connect")),
        };
        Ok(NodeBody::Sink(Box::new(RerunSink::create(p.str("application"), target, ctx.classes.clone())?)))
    },
};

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
            frames: 0,
        })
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
        let positions: Vec<[f32; 3]> = (0..p.len()).map(|i| p.position(i)).collect();
        let a = &frame.annotations;
        let mut points = Points3D::new(positions.iter().copied()).with_radii([0.03f32]);
        if let Some(semantic) = &a.semantic {
            points = points.with_class_ids(semantic.iter().copied());
        }
        rec.log("world/ego/lidar/points", &points)
            .map_err(|e| rerun_err("points", e))?;
        // Clusters and merged segments: each id its own colour.
        for (layer, ids) in [("clusters", &a.cluster), ("segments", &a.segment)] {
            if let Some(ids) = ids {
                let coloured = Points3D::new(positions.iter().copied())
                    .with_radii([0.03f32])
                    .with_colors(ids.iter().map(|&c| id_colour(c)));
                rec.log(format!("world/ego/lidar/{layer}"), &coloured)
                    .map_err(|e| rerun_err(layer, e))?;
            }
        }
        if let Some(instance) = &a.instance {
            let members: Vec<usize> = (0..p.len()).filter(|&i| instance[i] != 0).collect();
            let inst = Points3D::new(members.iter().map(|&i| positions[i]))
                .with_radii([0.04f32])
                .with_colors(members.iter().map(|&i| id_colour(instance[i])));
            rec.log("world/ego/lidar/instances", &inst)
                .map_err(|e| rerun_err("instances", e))?;
        }
        log_boxes(rec, "world/ego/lidar/boxes", &a.boxes, classes)?;
        if let Some(truth) = &frame.truth {
            if let Some(semantic) = &truth.semantic {
                let t = Points3D::new(positions.iter().copied())
                    .with_radii([0.03f32])
                    .with_class_ids(semantic.iter().copied());
                rec.log("world/ego/truth/points", &t)
                    .map_err(|e| rerun_err("truth points", e))?;
            }
            log_boxes(rec, "world/ego/truth/boxes", &truth.boxes, classes)?;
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
