//! Clicks shared between the sweeps of one drive: a click on a static surface
//! (a wall, a trunk, a pole) labels the same spot in the drive's other training
//! sweeps, found through their ego poses. The annotation budget stays the
//! same (each sweep still has only its own clicks), but each click is seen
//! from several viewpoints, which the rare static classes need most: at 20
//! clicks per sweep a pole or a trunk is clicked in one sweep of a hundred.
//!
//! Clicks of classes that move between sweeps (vehicles, people) stay in their
//! own sweep, and a shared click is kept only where the other sweep has a
//! point close to the clicked spot, so that an occluded or unseen spot labels
//! nothing.
//!
//! A run that trains on every few sweeps ([`ShareFrom::Log`]) can also place
//! the clicks of the sweeps it skips: those sweeps are read for their clicks
//! and pose only, and never trained on.

use nalgebra::Point3;
use rayon::prelude::*;

use crate::frame::{ClassTable, Frame, WeakLabel};
use crate::geometry::{KBest, Octree};

/// Whether and how a training run shares its clicks between sweeps.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ShareClicks {
    /// Each sweep has its own clicks only.
    Off,
    /// Shared clicks count as the sweep's own: they seed the expansion and the
    /// merge, and L_Att, L_Cls and L_Clus read them.
    Clicks,
    /// Shared clicks only seed the expansion and the merge, so they reach the
    /// network through the pseudo labels (L_WSL); the click terms read the
    /// sweep's own clicks, which keep their weight. The default: the shipped
    /// `models/sim-range-20` is trained so.
    #[default]
    Pseudo,
}

/// Classes whose objects move between sweeps: their clicks are not shared.
pub const MOVABLE: [&str; 8] = [
    "car",
    "truck",
    "other-vehicle",
    "person",
    "bicyclist",
    "motorcyclist",
    "bicycle",
    "motorcycle",
];

/// How close (metres) the nearest point of the other sweep must lie to the
/// clicked spot, near the sensor; grows by [`SLACK_PER_METRE`] with range,
/// as the sweep's points spread apart.
pub const MATCH_RADIUS: f32 = 0.1;

/// Metres of matching radius added per metre of range.
pub const SLACK_PER_METRE: f32 = 0.005;

/// What sharing added.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Shared {
    /// Clicks added to other sweeps.
    pub added: usize,
    /// Of those, how many land on a point whose truth is the click's class
    /// (measured only where the log has truth; never trained on).
    pub right: usize,
    /// Of those, how many land on a point with truth at all.
    pub with_truth: usize,
}

/// Where a run's shared clicks come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ShareFrom {
    /// The sweeps the run trains on (every `--stride`-th of the log); how
    /// runs shared before the setting existed.
    Trained,
    /// Every sweep of the log: those the stride skips give their clicks too,
    /// so a stride saves training time without leaving labels unread.
    #[default]
    Log,
}

/// A click of a static class placed in the world frame, ready to be moved
/// into any sweep of the drive (from a trained sweep, or donated by one the
/// stride skips, [`ShareFrom::Log`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WorldClick {
    /// The clicked point in world coordinates (the sweep's ego pose applied).
    pub at: Point3<f64>,
    /// The click's class.
    pub class: u16,
}

/// The clicks of `frame` on static classes, in world coordinates; none where
/// the sweep has no ego pose.
pub fn static_clicks(frame: &Frame, classes: &ClassTable) -> Vec<WorldClick> {
    let movable = movable_ids(classes);
    let Some(pose) = frame.ego_pose.map(|p| p.isometry()) else {
        return Vec::new();
    };
    frame
        .weak_labels
        .iter()
        .filter(|w| !movable.contains(&w.class))
        .map(|w| {
            let [x, y, z] = frame.points.position(w.point as usize);
            WorldClick {
                at: pose * Point3::new(f64::from(x), f64::from(y), f64::from(z)),
                class: w.class,
            }
        })
        .collect()
}

fn movable_ids(classes: &ClassTable) -> Vec<u16> {
    MOVABLE.iter().filter_map(|name| classes.id(name)).collect()
}

/// Share the static clicks of `frames` (sweeps of one drive, each with its
/// ego pose) among them, with `donated` (static clicks of the drive's other
/// sweeps, [`static_clicks`]) added to every one; sweeps without a pose
/// neither give nor take. A point keeps the first click it gets: its own
/// sweep's, then the others' in sweep order, then the donated ones.
pub fn share_clicks(frames: &mut [Frame], donated: &[WorldClick], classes: &ClassTable) -> Shared {
    // Every static click in world coordinates, with the training sweep it came
    // from (None: donated), so that a sweep does not take its own clicks again.
    let clicks: Vec<(Option<usize>, WorldClick)> = frames
        .iter()
        .enumerate()
        .flat_map(|(f, frame)| static_clicks(frame, classes).into_iter().map(move |c| (Some(f), c)))
        .chain(donated.iter().map(|&c| (None, c)))
        .collect();
    let added: Vec<Vec<WeakLabel>> = frames
        .par_iter()
        .enumerate()
        .map(|(g, frame)| {
            let Some(pose) = frame.ego_pose else {
                return Vec::new();
            };
            let to_sensor = pose.isometry().inverse();
            let cloud = &frame.points;
            let tree = Octree::build(&cloud.x, &cloud.y, &cloud.z, 32);
            let mut best = KBest::new(1);
            let mut taken: std::collections::HashSet<u32> = frame.weak_labels.iter().map(|w| w.point).collect();
            let mut out = Vec::new();
            for &(from, WorldClick { at, class }) in &clicks {
                if from == Some(g) {
                    continue;
                }
                let p = to_sensor * at;
                let spot = [p.x as f32, p.y as f32, p.z as f32];
                tree.knn(spot, 1, &mut best);
                let (Some(point), Some(d2)) = (best.indices().next(), best.sq_dists().next()) else {
                    continue;
                };
                let o = frame.sensor_origin;
                let range = ((spot[0] - o[0]).powi(2) + (spot[1] - o[1]).powi(2) + (spot[2] - o[2]).powi(2)).sqrt();
                let radius = MATCH_RADIUS + SLACK_PER_METRE * range;
                if d2 <= radius * radius && taken.insert(point) {
                    out.push(WeakLabel { point, class });
                }
            }
            out
        })
        .collect();
    let mut shared = Shared::default();
    for (frame, extra) in frames.iter_mut().zip(added) {
        let truth = frame.truth.as_ref().and_then(|t| t.semantic.as_ref());
        for w in &extra {
            if let Some(&t) = truth.and_then(|t| t.get(w.point as usize)) {
                if t != 0 {
                    shared.with_truth += 1;
                    shared.right += usize::from(t == w.class);
                }
            }
        }
        shared.added += extra.len();
        frame.weak_labels.extend(extra);
        frame.weak_labels.sort_by_key(|w| w.point);
    }
    shared
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::{GroundTruth, PointCloud, Pose};

    fn sweep(points: &[[f32; 3]], at: [f64; 3], clicks: &[(u32, &str)], classes: &ClassTable) -> Frame {
        let mut cloud = PointCloud::default();
        for &[x, y, z] in points {
            cloud.push(x, y, z, 0.0);
        }
        let mut frame = Frame::new(0, 0, "velo_link", cloud);
        frame.ego_pose = Some(Pose {
            translation: at,
            rotation: [0.0, 0.0, 0.0, 1.0],
        });
        frame.weak_labels = clicks
            .iter()
            .map(|&(point, name)| WeakLabel {
                point,
                class: classes.id(name).unwrap(),
            })
            .collect();
        frame
    }

    #[test]
    fn static_clicks_label_the_same_spot_in_the_other_sweeps() {
        let classes = ClassTable::default();
        // A pole at world (10, 2, 1) and a car at world (5, -2, 0.5). Sweep A
        // stands at the origin, sweep B 4 m further along x, so B sees the pole
        // at (6, 2, 1); sweep C has no pose.
        let a = sweep(
            &[[10.0, 2.0, 1.0], [5.0, -2.0, 0.5], [3.0, 0.0, -1.7]],
            [0.0; 3],
            &[(0, "pole"), (1, "car")],
            &classes,
        );
        let b = sweep(
            &[[1.0, 0.0, -1.7], [6.03, 2.0, 1.0], [1.0, -2.0, 0.5]],
            [4.0, 0.0, 0.0],
            &[],
            &classes,
        );
        let mut c = sweep(&[[10.0, 2.0, 1.0]], [0.0; 3], &[], &classes);
        c.ego_pose = None;
        let mut frames = vec![a, b, c];
        frames[1].truth = Some(GroundTruth {
            semantic: Some(vec![classes.id("road").unwrap(), classes.id("pole").unwrap(), 0]),
            ..Default::default()
        });
        let shared = share_clicks(&mut frames, &[], &classes);
        // The pole's click lands on B's point 1 (3 cm off, within 0.1 + 0.005 · 6.3 m);
        // the car's stays in A, and C neither gives nor takes.
        assert_eq!(
            frames[1].weak_labels,
            vec![WeakLabel {
                point: 1,
                class: classes.id("pole").unwrap()
            }]
        );
        assert_eq!(frames[0].weak_labels.len(), 2);
        assert!(frames[2].weak_labels.is_empty());
        assert_eq!(
            shared,
            Shared {
                added: 1,
                right: 1,
                with_truth: 1
            }
        );
    }

    #[test]
    fn clicks_of_untrained_sweeps_are_donated_to_the_trained_ones() {
        let classes = ClassTable::default();
        // An untrained sweep at world (2, 0, 0) clicked a trunk at (12, 1, 0.5)
        // and a car; the trained sweep stands at (4, 0, 0), so it sees the trunk
        // at (8, 1, 0.5), and a second, pose-less one takes nothing.
        let donor = sweep(
            &[[10.0, 1.0, 0.5], [3.0, -2.0, 0.5]],
            [2.0, 0.0, 0.0],
            &[(0, "trunk"), (1, "car")],
            &classes,
        );
        let donated = static_clicks(&donor, &classes);
        assert_eq!(
            donated,
            vec![WorldClick {
                at: Point3::new(12.0, 1.0, 0.5),
                class: classes.id("trunk").unwrap()
            }]
        );
        let trained = sweep(&[[0.0, 5.0, 0.0], [8.02, 1.0, 0.5]], [4.0, 0.0, 0.0], &[], &classes);
        let mut blind = sweep(&[[12.0, 1.0, 0.5]], [0.0; 3], &[], &classes);
        blind.ego_pose = None;
        let mut frames = vec![trained, blind];
        let shared = share_clicks(&mut frames, &donated, &classes);
        assert_eq!(
            frames[0].weak_labels,
            vec![WeakLabel {
                point: 1,
                class: classes.id("trunk").unwrap()
            }]
        );
        assert!(frames[1].weak_labels.is_empty());
        assert_eq!(shared.added, 1);
    }

    #[test]
    fn a_spot_the_other_sweep_does_not_see_labels_nothing() {
        let classes = ClassTable::default();
        let a = sweep(&[[10.0, 2.0, 1.0]], [0.0; 3], &[(0, "trunk")], &classes);
        // B's nearest point to the clicked spot is 0.5 m away: too far at 6 m.
        let b = sweep(&[[6.0, 2.5, 1.0]], [4.0, 0.0, 0.0], &[], &classes);
        // D has a point on the spot, clicked as building in D: it keeps its own
        // click, and the building click finds A's point taken by the trunk.
        let d = sweep(&[[6.0, 2.0, 1.03]], [4.0, 0.0, 0.0], &[(0, "building")], &classes);
        let mut frames = vec![a, b, d];
        let shared = share_clicks(&mut frames, &[], &classes);
        assert_eq!(shared, Shared::default());
        assert!(frames[1].weak_labels.is_empty());
        assert_eq!(frames[0].weak_labels[0].class, classes.id("trunk").unwrap());
        assert_eq!(frames[2].weak_labels[0].class, classes.id("building").unwrap());
        assert_eq!(frames[0].weak_labels.len() + frames[2].weak_labels.len(), 2);
    }
}
