//! Instances and 3D boxes (DESIGN §6, the paper's §III-C): thing segments
//! split into objects, a box fitted to each, boxes compared by rotated
//! intersection over union and thinned by non-maximum suppression.
//!
//! One concept per file: [`cells`] (bird's-eye grid cells), [`iou`] (rotated bird's-eye and 3D overlap),
//! [`fit`] (a box from an object's points), [`ground`] (the ground's height
//! under an object), [`nms`], [`instances`] (segments of thing classes
//! into objects), [`votes`] (the detection head's per-point votes grouped
//! into boxes), [`shapes`] (car-shaped groups of far points standing above the ground).

pub mod cells;
pub mod fit;
pub mod ground;
pub mod instances;
pub mod iou;
pub mod nms;
pub mod shapes;
pub mod votes;

pub use fit::{fit_box, typical_size, FitMode};
pub use ground::GroundGrid;
pub use instances::{instances_of, InstanceConfig};
pub use iou::{bev_iou, iou_3d};
pub use nms::{nms, nms_first_then};
pub use votes::{group_votes, VoteGroup, VoteGrouping};

use crate::error::{Error, Result};
use crate::frame::{Box3, ClassTable, Frame, PointCloud, ThingScores};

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

/// Default [`DetectConfig::candidates`], chosen on simulated seeds 100-101
/// (docs/results.md): car recall@0.5 0.659 → 0.715 for 1.8× the car boxes;
/// lower thresholds found a few more cars for many more boxes (0.05: 0.723
/// for 2.6×).
pub const CANDIDATES: f32 = 0.1;

/// Settings of [`annotate`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectConfig {
    /// How segments become objects.
    pub instances: InstanceConfig,
    /// Oriented (driving) or axis-aligned (indoor) boxes.
    pub mode: FitMode,
    /// Grow boxes of objects seen in part to their class's typical size.
    pub partial_views: bool,
    /// Points at which a box's score is halved: the score is its confidence
    /// (a fitted box's class confidence, a learned box's objectness times its
    /// class share) times `n / (n + support)` for a box of `n` points (or
    /// voters), so boxes of many points rank first (0: the confidence alone).
    pub support: f32,
    /// Boxes of one class overlapping by more bird's-eye IoU than this keep only the best.
    pub nms: f64,
    /// Fitted, learned or both.
    pub source: BoxSource,
    /// How learned boxes are grouped from the votes.
    pub votes: VoteGrouping,
    /// Refit each learned box to the points that voted for it (the fitter's
    /// box, the head's class and score); else the votes' mean box.
    pub refit: bool,
    /// Points the network does not call a thing but gives a thing class at
    /// least this probability (the frame's `thing_scores`) are fitted as that
    /// class: with the points it calls that class in their segment they make
    /// one object (a car called car only in part is boxed from all of it);
    /// alone they make a candidate object, scored by that probability, ranked
    /// after every other box and kept only where no box of its class overlaps
    /// it. The points keep the network's class, and only those it calls a
    /// thing carry an instance. Above 1, none.
    pub candidates: f32,
    /// Car-shaped groups of standing points ([`shapes::car_shaped`]) complete
    /// the far car objects of a few points they hold, and, where they hold no
    /// car object, are boxed as car candidates, scored by the network's mean
    /// car probability over their points (the frame's `thing_scores`) times
    /// their support, ranked with the other candidates.
    pub shapes: bool,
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
            refit: true,
            candidates: CANDIDATES,
            shapes: true,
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

/// The factor `n / (n + support)` a box of `n` points scales its confidence by
/// ([`DetectConfig::support`]).
fn supported(n: usize, support: f32) -> f32 {
    let n = n as f32;
    n / (n + support)
}

/// A box of class `class` fitted to the cloud's points `members`, grown to the
/// class's typical size where seen in part and reaching down to the ground
/// under it; class set, score and instance left for the caller.
fn fit_members(
    points: &PointCloud,
    members: &[u32],
    class: u16,
    ground: &GroundGrid,
    config: &DetectConfig,
    classes: &ClassTable,
) -> Option<Box3> {
    let p = points;
    let xyz: Vec<[f32; 3]> = members
        .iter()
        .map(|&i| [p.x[i as usize], p.y[i as usize], p.z[i as usize]])
        .collect();
    let typical = config.partial_views.then(|| typical_size_of(classes, class)).flatten();
    let (cx, cy) = instances::centre_of(members, &p.x, &p.y);
    let mut b = fit_box(&xyz, config.mode, typical, ground.height_near(cx, cy))?;
    b.class = class;
    Some(b)
}

/// Instances of a cloud from per-point classes and segments, and a box fitted
/// to each (before NMS): the instance id per point and the boxes, each naming
/// its instance. A box's score is the share of its segment of its class, times
/// its points' mean `score` where given, times its support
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
    let ground = GroundGrid::new(&p.x, &p.y, &p.z, semantic, classes);
    let (instance, objects) = instances_of_classes(p, semantic, segment, config, classes);
    let boxes = fit_instances(p, &objects, score, &ground, config, classes);
    (instance, boxes)
}

/// A box for each of `objects` (those with points enough to fit), naming its
/// instance, scored as [`fit_objects`] says.
fn fit_instances<'a>(
    points: &PointCloud,
    objects: impl IntoIterator<Item = &'a instances::Instance>,
    score: Option<&[f32]>,
    ground: &GroundGrid,
    config: &DetectConfig,
    classes: &ClassTable,
) -> Vec<Box3> {
    let mut boxes = Vec::new();
    for object in objects {
        let Some(mut b) = fit_members(points, &object.points, object.class, ground, config, classes) else {
            continue;
        };
        b.instance = object.id;
        let confidence = match score {
            Some(score) => {
                object.score * object.points.iter().map(|&i| score[i as usize]).sum::<f32>()
                    / object.points.len() as f32
            }
            None => object.score,
        };
        // A fit to a handful of points is a guess: far objects, fragments the
        // network calls car. Ranked by their points, they come after the surer boxes.
        b.score = confidence * supported(object.points.len(), config.support);
        boxes.push(b);
    }
    boxes
}

/// Voters whose point lies further than this, metres, beyond the voted box's
/// half diagonal in bird's-eye view are left out of its refit: a point of
/// another object whose vote strayed into the group.
const REFIT_REACH: f32 = 1.0;

/// The learned box of `group` refitted to its voters' points
/// ([`DetectConfig::refit`]): the head finds and classes the object, the
/// points place it. Its class and score stay the head's; where too few voters
/// lie near the box to fit, the voted box stays.
fn refit_to_voters(
    points: &PointCloud,
    group: &VoteGroup,
    ground: &GroundGrid,
    config: &DetectConfig,
    classes: &ClassTable,
) -> Box3 {
    let voted = group.boxed;
    let reach = 0.5 * voted.size[0].hypot(voted.size[1]) + REFIT_REACH;
    let (vx, vy) = (voted.center[0], voted.center[1]);
    let near: Vec<u32> = group
        .voters
        .iter()
        .copied()
        .filter(|&i| (points.x[i as usize] - vx).hypot(points.y[i as usize] - vy) <= reach)
        .collect();
    match fit_members(points, &near, voted.class, ground, config, classes) {
        Some(fit) => Box3 {
            center: fit.center,
            size: fit.size,
            yaw: fit.yaw,
            ..voted
        },
        None => voted,
    }
}

/// The classes and scores objects are fitted from when candidates are on
/// ([`DetectConfig::candidates`]): the network's class and its probability,
/// except that a point of a stuff class whose most probable thing class
/// reaches the threshold takes that class at that probability. A car the
/// network calls car in part and terrain elsewhere is then boxed from its
/// whole visible body, and one it only leans towards becomes a candidate.
fn fitting_classes(
    semantic: &[u16],
    semantic_score: Option<&[f32]>,
    things: &ThingScores,
    config: &DetectConfig,
    classes: &ClassTable,
) -> (Vec<u16>, Vec<f32>) {
    semantic
        .iter()
        .enumerate()
        .map(|(i, &c)| {
            let (thing, p) = (things.class[i], things.score[i]);
            if !classes.is_thing(c) && p >= config.candidates {
                (thing, p)
            } else {
                (c, semantic_score.map_or(1.0, |s| s[i]))
            }
        })
        .unzip()
}

/// Objects of fewer points than this are far cars seen in part, which a
/// car-shaped group they lie in completes ([`car_shaped_candidates`]).
const SHAPE_COMPLETES: usize = 30;

/// The car-shaped groups of the frame's standing points ([`DetectConfig::shapes`]):
/// a group that holds points of exactly one car object of fewer than
/// [`SHAPE_COMPLETES`] points adds its points to that object (the rest of a far
/// car the network calls pole or vegetation); a group that holds no car object
/// is returned as a car candidate, scored by the network's mean car
/// probability over its points times its support.
fn car_shaped_candidates(
    frame: &Frame,
    objects: &mut [instances::Instance],
    instance: &[u32],
    ground: &GroundGrid,
    config: &DetectConfig,
    classes: &ClassTable,
) -> Vec<Box3> {
    let Some(car) = classes.id("car") else {
        return Vec::new();
    };
    let p = &frame.points;
    let things = frame.annotations.thing_scores.as_ref();
    let car_probability = |i: u32| {
        things.map_or(0.0, |t| {
            if t.class[i as usize] == car {
                t.score[i as usize]
            } else {
                0.0
            }
        })
    };
    let coarse = shapes::COARSE_GROUND.map(|(cell, reach)| ground.coarsened(cell, reach));
    // Only far points: near the sensor the network calls its cars, and the
    // grouping of every point would cost more than the rest of `detect`.
    let far: Vec<u32> = (0..p.len() as u32)
        .filter(|&i| p.x[i as usize].hypot(p.y[i as usize]) >= SHAPES_FROM)
        .collect();
    let mut candidates = Vec::new();
    let (cell, min_points) = (config.instances.cell, config.instances.min_points);
    for group in shapes::car_shaped(p, &far, ground, &coarse, cell, min_points) {
        let mut cars: Vec<u32> = group
            .iter()
            .map(|&i| instance[i as usize])
            .filter(|&id| id != 0 && objects[id as usize - 1].class == car)
            .collect();
        cars.sort_unstable();
        cars.dedup();
        match cars[..] {
            [] => {
                let Some(mut b) = fit_members(p, &group, car, ground, config, classes) else {
                    continue;
                };
                let lean = group.iter().map(|&i| car_probability(i)).sum::<f32>() / group.len() as f32;
                // A floor keeps the groups the network gives no car probability at all in the ranking, by support.
                b.score = lean.max(SHAPE_FLOOR) * supported(group.len(), config.support);
                candidates.push(b);
            }
            [id] if objects[id as usize - 1].points.len() < SHAPE_COMPLETES => {
                let object = &mut objects[id as usize - 1];
                object
                    .points
                    .extend(group.iter().filter(|&&i| instance[i as usize] != id));
                object.points.sort_unstable();
            }
            _ => {}
        }
    }
    candidates
}

/// Range, metres in bird's-eye view, from which points are grouped into car
/// shapes ([`car_shaped_candidates`]): on the tuning seeds 100-101 the cars
/// the weak network missed lay 35-120 m off, a few at 20 m.
const SHAPES_FROM: f32 = 15.0;

/// The least car probability a car-shaped group is scored with ([`car_shaped_candidates`]).
const SHAPE_FLOOR: f32 = 1e-3;

/// Instances and boxes of a frame from its predicted classes (`semantic`, the
/// network's) and merged `segment`s: writes `instance` and `boxes`. Fitted
/// boxes come from [`fit_objects`]; learned ones from the frame's
/// `object_votes` (a model trained with `--task detect`); with the frame's
/// `thing_scores`, the points leaning to a thing class are fitted with it
/// ([`DetectConfig::candidates`]).
pub fn annotate(frame: &mut Frame, config: &DetectConfig, classes: &ClassTable) -> Result<()> {
    let a = &frame.annotations;
    let (Some(semantic), Some(segment)) = (a.semantic.as_deref(), a.segment.as_deref()) else {
        return Err(Error::msg(
            "detect needs predicted classes and segments: put it after `merge` and `segment`",
        ));
    };
    let p = &frame.points;
    let leaning = a
        .thing_scores
        .as_ref()
        .filter(|_| config.candidates <= 1.0)
        .map(|things| fitting_classes(semantic, a.semantic_score.as_deref(), things, config, classes));
    let (fit_semantic, fit_score) = match &leaning {
        Some((class, score)) => (class.as_slice(), Some(score.as_slice())),
        None => (semantic, a.semantic_score.as_deref()),
    };
    // Fitted and refitted boxes reach down to the ground; learned boxes kept as
    // the head voted them need no grid.
    let ground = (config.source != BoxSource::Learned || config.refit || leaning.is_some() || config.shapes)
        .then(|| GroundGrid::new(&p.x, &p.y, &p.z, semantic, classes));
    let ground = ground.as_ref();
    let (mut instance, mut objects) = instances_of_classes(p, fit_semantic, segment, config, classes);
    let shaped = match (config.shapes, ground) {
        (true, Some(ground)) => car_shaped_candidates(frame, &mut objects, &instance, ground, config, classes),
        _ => Vec::new(),
    };
    // Which objects hold points the network calls a thing, and which points it
    // only leans towards; instances label only the former (without candidates
    // the latter are in no object).
    let (mut called, mut leans) = (vec![false; objects.len() + 1], vec![false; objects.len() + 1]);
    for (id, &c) in instance.iter_mut().zip(semantic) {
        if classes.is_thing(c) {
            called[*id as usize] = true;
        } else {
            leans[*id as usize] = true;
            *id = 0;
        }
    }
    // With learned boxes only the objects with leaning points are boxed here, as candidates.
    let wanted = objects
        .iter()
        .filter(|o| config.source != BoxSource::Learned || leans[o.id as usize]);
    let fitted = match ground {
        Some(ground) => fit_instances(p, wanted, fit_score, ground, config, classes),
        None => Vec::new(),
    };
    // An object made only of points the network leans towards is a candidate,
    // and names no instance; with learned boxes, so is one it calls in part
    // (its called points alone have no fitted box there).
    let (mut candidates, fitted): (Vec<Box3>, Vec<Box3>) = fitted
        .into_iter()
        .map(|b| {
            if called[b.instance as usize] {
                b
            } else {
                Box3 { instance: 0, ..b }
            }
        })
        .partition(|b| b.instance == 0 || config.source == BoxSource::Learned);
    candidates.extend(shaped);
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
            let groups = group_votes(votes, semantic, |c| classes.is_thing(c), &config.votes);
            groups
                .iter()
                .map(|group| {
                    let mut b = if config.refit {
                        refit_to_voters(p, group, ground.expect("built for the refit"), config, classes)
                    } else {
                        group.boxed
                    };
                    // Ranked by support as the fitted boxes are, so that in `both` a
                    // learned box of a dozen voters does not outrank a car of hundreds.
                    b.score *= supported(group.voters.len(), config.support);
                    b
                })
                .collect()
        }
    };
    let boxes = match config.source {
        BoxSource::Fitted => nms(&fitted, config.nms),
        BoxSource::Learned => nms(&learned, config.nms),
        BoxSource::Both => nms_first_then(&fitted, &learned, config.nms),
    };
    // Candidates rank after every other box, and stay only where none of their class overlaps them.
    let boxes = if candidates.is_empty() {
        boxes
    } else {
        nms_first_then(&boxes, &candidates, config.nms)
    };
    frame.annotations.boxes = boxes;
    frame.annotations.instance = Some(instance);
    Ok(())
}
