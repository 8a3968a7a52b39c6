//! Instances and 3D boxes (DESIGN §6, the paper's §III-C): thing segments
//! split into objects, a box fitted to each, boxes compared by rotated
//! intersection over union and thinned by non-maximum suppression.
//!
//! One concept per file: [`iou`] (rotated bird's-eye and 3D overlap),
//! [`fit`] (a box from an object's points), [`ground`] (the ground's height
//! under an object), [`nms`], and [`instances`] (segments of thing classes
//! into objects).

pub mod fit;
pub mod ground;
pub mod instances;
pub mod iou;
pub mod nms;

pub use fit::{fit_box, typical_size, FitMode};
pub use ground::GroundGrid;
pub use instances::{instances_of, InstanceConfig};
pub use iou::{bev_iou, iou_3d};
pub use nms::nms;

use crate::error::{Error, Result};
use crate::frame::{ClassTable, Frame};

/// Settings of [`annotate`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectConfig {
    /// How segments become objects.
    pub instances: InstanceConfig,
    /// Oriented (driving) or axis-aligned (indoor) boxes.
    pub mode: FitMode,
    /// Grow boxes of objects seen in part to their class's typical size.
    pub partial_views: bool,
    /// Boxes of one class overlapping by more bird's-eye IoU than this keep only the best.
    pub nms: f64,
}

impl Default for DetectConfig {
    fn default() -> Self {
        Self {
            instances: InstanceConfig::default(),
            mode: FitMode::Oriented,
            partial_views: true,
            nms: 0.1,
        }
    }
}

/// Instances and fitted boxes of a frame from its predicted classes
/// (`semantic`, the network's) and merged `segment`s: writes `instance` and
/// `boxes`. A box's score is its points' mean class score where the network
/// gave one (`semantic_score`), else the share of its segment of its class.
pub fn annotate(frame: &mut Frame, config: &DetectConfig, classes: &ClassTable) -> Result<()> {
    let a = &frame.annotations;
    let (Some(semantic), Some(segment)) = (a.semantic.as_deref(), a.segment.as_deref()) else {
        return Err(Error::msg(
            "detect needs predicted classes and segments: put it after `merge` and `segment`",
        ));
    };
    let p = &frame.points;
    let (instance, objects) = instances_of(&p.x, &p.y, semantic, segment, |c| classes.is_thing(c), config.instances);
    let ground = GroundGrid::new(&p.x, &p.y, &p.z, semantic, classes);
    let mut boxes = Vec::with_capacity(objects.len());
    for object in &objects {
        let points: Vec<[f32; 3]> = object
            .points
            .iter()
            .map(|&i| [p.x[i as usize], p.y[i as usize], p.z[i as usize]])
            .collect();
        let typical = config
            .partial_views
            .then(|| classes.get(object.class).and_then(|c| typical_size(&c.name)))
            .flatten();
        let (cx, cy) = instances::centre_of(&object.points, &p.x, &p.y);
        let Some(mut b) = fit_box(&points, config.mode, typical, ground.height_near(cx, cy)) else {
            continue;
        };
        b.class = object.class;
        b.instance = object.id;
        b.score = match a.semantic_score.as_deref() {
            Some(score) => object.points.iter().map(|&i| score[i as usize]).sum::<f32>() / object.points.len() as f32,
            None => object.score,
        };
        boxes.push(b);
    }
    frame.annotations.boxes = nms(&boxes, config.nms);
    frame.annotations.instance = Some(instance);
    Ok(())
}
