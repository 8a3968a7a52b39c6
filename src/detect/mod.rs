//! Instances and 3D boxes (DESIGN §6, the paper's §III-C): thing segments
//! split into objects, a box fitted to each, boxes compared by rotated
//! intersection over union and thinned by non-maximum suppression.
//!
//! One concept per file: [`iou`] (rotated bird's-eye and 3D overlap),
//! [`fit`] (a box from an object's points), [`ground`] (the ground's height
//! under an object), [`nms`], [`instances`] (segments of thing classes
//! into objects), [`votes`] (the detection head's per-point votes grouped
//! into boxes).

pub mod fit;
pub mod ground;
pub mod instances;
pub mod iou;
pub mod nms;
pub mod votes;

pub use fit::{fit_box, typical_size, FitMode};
pub use ground::GroundGrid;
pub use instances::{instances_of, InstanceConfig};
pub use iou::{bev_iou, iou_3d};
pub use nms::{nms, nms_first_then};
pub use votes::{group_votes, VoteGrouping};

use crate::error::{Error, Result};
use crate::frame::{Box3, ClassTable, Frame, PointCloud};

/// Where a frame's boxes come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BoxSource {
    /// A box fitted to each instance.
    Fitted,
    /// The detection head's votes, grouped ([`votes::group_votes`]).
    Learned,
    /// Both, merged by NMS in which the fitted boxes outrank the learned
    /// ones: a fitted box is measured on its instance's points, and the
    /// head's box, grouped from votes, is looser (docs/results.md); a learned
    /// box is kept where it finds an object no fitted box covers.
    Both,
}

/// Default [`DetectConfig::support`], tuned on simulated seeds 100-101
/// (docs/results.md): a box of 30 points ranks at half its class confidence.
pub const SUPPORT: f32 = 30.0;

/// Settings of [`annotate`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectConfig {
    /// How segments become objects.
    pub instances: InstanceConfig,
    /// Oriented (driving) or axis-aligned (indoor) boxes.
    pub mode: FitMode,
    /// Grow boxes of objects seen in part to their class's typical size.
    pub partial_views: bool,
    /// Points at which a fitted box's score is halved: the score is its class
    /// confidence times `n / (n + support)` for an object of `n` points, so
    /// boxes of many points rank first (0: the class confidence alone).
    pub support: f32,
    /// Boxes of one class overlapping by more bird's-eye IoU than this keep only the best.
    pub nms: f64,
    /// Fitted, learned or both.
    pub source: BoxSource,
    /// How learned boxes are grouped from the votes.
    pub votes: VoteGrouping,
}

impl Default for DetectConfig {
    fn default() -> Self {
        Self {
            instances: InstanceConfig::default(),
            mode: FitMode::Oriented,
            partial_views: true,
            support: SUPPORT,
            nms: 0.1,
            source: BoxSource::Fitted,
            votes: VoteGrouping::default(),
        }
    }
}

/// The typical size of class `c` of `classes`, where it is a thing class with one.
fn typical_size_of(classes: &ClassTable, c: u16) -> Option<[f32; 3]> {
    classes.get(c).and_then(|info| typical_size(&info.name))
}

/// [`instances_of`] with the class table's things and their typical sizes.
fn instances_of_classes(
    points: &PointCloud,
    semantic: &[u16],
    segment: &[u32],
    config: &DetectConfig,
    classes: &ClassTable,
) -> (Vec<u32>, Vec<instances::Instance>) {
    instances_of(
        &points.x,
        &points.y,
        semantic,
        segment,
        |c| classes.is_thing(c),
        |c| typical_size_of(classes, c),
        config.instances,
    )
}

/// Instances of a cloud from per-point classes and segments, and a box fitted
/// to each (before NMS): the instance id per point and the boxes, each naming
/// its instance. A box's score is its points' mean `score` where given, else
/// the share of its segment of its class, times its support
/// ([`DetectConfig::support`]). The trainer fits pseudo boxes with
/// it from the pseudo labels; [`annotate`] from the network's classes.
pub fn fit_objects(
    points: &PointCloud,
    semantic: &[u16],
    segment: &[u32],
    score: Option<&[f32]>,
    config: &DetectConfig,
    classes: &ClassTable,
) -> (Vec<u32>, Vec<Box3>) {
    let p = points;
    let (instance, objects) = instances_of_classes(p, semantic, segment, config, classes);
    let ground = GroundGrid::new(&p.x, &p.y, &p.z, semantic, classes);
    let mut boxes = Vec::with_capacity(objects.len());
    for object in &objects {
        let members: Vec<[f32; 3]> = object
            .points
            .iter()
            .map(|&i| [p.x[i as usize], p.y[i as usize], p.z[i as usize]])
            .collect();
        let typical = config
            .partial_views
            .then(|| typical_size_of(classes, object.class))
            .flatten();
        let (cx, cy) = instances::centre_of(&object.points, &p.x, &p.y);
        let Some(mut b) = fit_box(&members, config.mode, typical, ground.height_near(cx, cy)) else {
            continue;
        };
        b.class = object.class;
        b.instance = object.id;
        let n = object.points.len() as f32;
        let confidence = match score {
            Some(score) => object.points.iter().map(|&i| score[i as usize]).sum::<f32>() / n,
            None => object.score,
        };
        // A fit to a handful of points is a guess: far objects, fragments the
        // network calls car. Ranked by their points, they come after the surer boxes.
        b.score = confidence * n / (n + config.support);
        boxes.push(b);
    }
    (instance, boxes)
}

/// Instances and boxes of a frame from its predicted classes (`semantic`, the
/// network's) and merged `segment`s: writes `instance` and `boxes`. Fitted
/// boxes come from [`fit_objects`]; learned ones from the frame's
/// `object_votes` (a model trained with `--task detect`).
pub fn annotate(frame: &mut Frame, config: &DetectConfig, classes: &ClassTable) -> Result<()> {
    let a = &frame.annotations;
    let (Some(semantic), Some(segment)) = (a.semantic.as_deref(), a.segment.as_deref()) else {
        return Err(Error::msg(
            "detect needs predicted classes and segments: put it after `merge` and `segment`",
        ));
    };
    let p = &frame.points;
    let (instance, fitted) = if config.source == BoxSource::Learned {
        // The instances still label the points; only their fitted boxes are not wanted.
        let (instance, _) = instances_of_classes(p, semantic, segment, config, classes);
        (instance, Vec::new())
    } else {
        fit_objects(p, semantic, segment, a.semantic_score.as_deref(), config, classes)
    };
    let learned = match config.source {
        BoxSource::Fitted => Vec::new(),
        BoxSource::Learned | BoxSource::Both => {
            let Some(votes) = a.object_votes.as_deref() else {
                return Err(Error::msg(
                    "detect.boxes = learned or both needs the detection head's votes, which `segment` gives \
                     with a model trained by `lidarflow train --task detect`; this frame has none (its model has no \
                     detection head; detect.boxes = \"fitted\" boxes the instances instead)",
                ));
            };
            group_votes(votes, semantic, |c| classes.is_thing(c), &config.votes)
        }
    };
    frame.annotations.boxes = match config.source {
        BoxSource::Fitted => nms(&fitted, config.nms),
        BoxSource::Learned => nms(&learned, config.nms),
        BoxSource::Both => nms_first_then(&fitted, &learned, config.nms),
    };
    frame.annotations.instance = Some(instance);
    Ok(())
}
