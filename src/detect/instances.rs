//! Objects from segments: the points of a thing class in a merged segment are
//! an instance, whatever else the segment holds (a far car the merge joined to
//! the road or a wall: the segment's class purity is about 0.93); a piece that
//! holds two objects (two parked cars touching in the merge) is split where its
//! bird's-eye footprint has a gap. A segment
//! no larger than one object of its class is never split: near the sensor a
//! car's roof is seen at a grazing angle, its scan lines far apart, and its
//! footprint is striped with gaps that are not between objects.

use super::cells::touching_groups;

/// Settings of [`instances_of`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct InstanceConfig {
    /// Bird's-eye grid cell, metres: points in cells that touch (8-neighbours)
    /// are one object; a gap of a cell or more splits a segment.
    pub cell: f32,
    /// Points an object needs; a smaller piece joins the nearest object.
    /// Default 5, the fewest a truth box needs to count in `lidarflow eval`:
    /// on the tuning seeds 100-101 it found more far cars than 10 did, at the same AP.
    pub min_points: usize,
}

impl Default for InstanceConfig {
    fn default() -> Self {
        Self {
            cell: 0.3,
            min_points: 5,
        }
    }
}

/// One object: its id (unique in the frame, from 1), class, the share of its
/// segment's points predicted as that class, and its points.
#[derive(Debug, Clone, PartialEq)]
pub struct Instance {
    /// Id, unique in the frame (1, 2, …).
    pub id: u32,
    /// Class id.
    pub class: u16,
    /// Share of the segment's points predicted as `class`, in (0, 1].
    pub score: f32,
    /// Indices of its points.
    pub points: Vec<u32>,
}

/// Bird's-eye centre of the points `members` of columns `x`, `y`.
pub fn centre_of(members: &[u32], x: &[f32], y: &[f32]) -> (f32, f32) {
    let n = members.len().max(1) as f32;
    let (sx, sy) = members
        .iter()
        .fold((0.0, 0.0), |(sx, sy), &p| (sx + x[p as usize], sy + y[p as usize]));
    (sx / n, sy / n)
}

/// The pieces of `points` whose bird's-eye cells touch, largest first; a
/// piece under `min_points` joins the piece whose centre is nearest.
fn split_by_gaps(points: &[u32], x: &[f32], y: &[f32], config: InstanceConfig) -> Vec<Vec<u32>> {
    let out = touching_groups(points, x, y, config.cell);
    let (mut large, mut small) = (Vec::new(), Vec::new());
    for (i, piece) in out.into_iter().enumerate() {
        if i == 0 || piece.len() >= config.min_points {
            large.push(piece);
        } else {
            small.push(piece);
        }
    }
    // A stray piece joins the object whose centre is nearest its own.
    let centre = |piece: &[u32]| centre_of(piece, x, y);
    let centres: Vec<(f32, f32)> = large.iter().map(|piece| centre(piece)).collect();
    for piece in small {
        let (cx, cy) = centre(&piece);
        let nearest = (0..large.len())
            .min_by(|&a, &b| {
                let d = |i: usize| (centres[i].0 - cx).powi(2) + (centres[i].1 - cy).powi(2);
                d(a).total_cmp(&d(b))
            })
            .expect("the largest piece is always kept");
        large[nearest].extend(piece);
    }
    for piece in &mut large {
        piece.sort_unstable();
    }
    large.retain(|piece| piece.len() >= config.min_points);
    large
}

/// Slack on a class's typical length and width within which a footprint is
/// one object (cars run from 3.5 to 5 m and are 1.6 to 2 m wide).
const ONE_OBJECT_SLACK: [f32; 2] = [1.25, 1.5];

/// The bird's-eye extents of `points` along their principal axes, the longer first.
pub fn principal_extents(points: &[u32], x: &[f32], y: &[f32]) -> (f32, f32) {
    let (cx, cy) = centre_of(points, x, y);
    let offsets = || points.iter().map(|&p| (x[p as usize] - cx, y[p as usize] - cy));
    let (sxx, sxy, syy) = offsets().fold((0.0, 0.0, 0.0), |(a, b, c), (dx, dy)| {
        (a + dx * dx, b + dx * dy, c + dy * dy)
    });
    let axes = nalgebra::Matrix2::new(sxx, sxy, sxy, syy)
        .symmetric_eigen()
        .eigenvectors;
    let extent = |axis: nalgebra::Vector2<f32>| {
        let (lo, hi) = offsets().fold((f32::MAX, f32::MIN), |(lo, hi), (dx, dy)| {
            let t = axis.x * dx + axis.y * dy;
            (lo.min(t), hi.max(t))
        });
        hi - lo
    };
    let (a, b) = (extent(axes.column(0).into()), extent(axes.column(1).into()));
    if a >= b {
        (a, b)
    } else {
        (b, a)
    }
}

/// Whether the bird's-eye footprint of `points` fits in one object of
/// `typical` size: its [`principal_extents`] within [`ONE_OBJECT_SLACK`] of
/// the typical length and width.
fn fits_one_object(points: &[u32], x: &[f32], y: &[f32], typical: [f32; 3]) -> bool {
    let (long, short) = principal_extents(points, x, y);
    long <= typical[0] * ONE_OBJECT_SLACK[0] && short <= typical[1] * ONE_OBJECT_SLACK[1]
}

/// Instances of a frame from its predicted classes and merged segments:
/// per point, the instance id (0 for stuff and unsegmented points), and the
/// instances. Each thing class with at least `min_points` points in a segment
/// makes objects of those points, the class with most points first.
/// `is_thing` tells thing classes; `typical` a thing class's typical size
/// (length, width, height), where known: points within it are one object,
/// whatever gaps their footprint has.
pub fn instances_of(
    x: &[f32],
    y: &[f32],
    semantic: &[u16],
    segment: &[u32],
    is_thing: impl Fn(u16) -> bool,
    typical: impl Fn(u16) -> Option<[f32; 3]>,
    config: InstanceConfig,
) -> (Vec<u32>, Vec<Instance>) {
    // Only segments holding a thing point can be objects; most segments are ground and walls.
    // Segment ids are dense (1, 2, …), so each segment's points gather by index, not by hashing.
    let top = segment.iter().copied().max().unwrap_or(0) as usize;
    let mut candidate = vec![false; top + 1];
    for (&s, &c) in segment.iter().zip(semantic) {
        if s != 0 && is_thing(c) {
            candidate[s as usize] = true;
        }
    }
    let mut members: Vec<Vec<u32>> = vec![Vec::new(); top + 1];
    for (i, &s) in segment.iter().enumerate() {
        if candidate[s as usize] {
            members[s as usize].push(i as u32);
        }
    }
    let mut instance = vec![0u32; x.len()];
    let mut instances = Vec::new();
    for points in members.into_iter().filter(|m| !m.is_empty()) {
        // A segment holds a few classes: a short list beats a map.
        let mut votes: Vec<(u16, usize)> = Vec::new();
        for &p in &points {
            let c = semantic[p as usize];
            match votes.iter_mut().find(|v| v.0 == c) {
                Some(v) => v.1 += 1,
                None => votes.push((c, 1)),
            }
        }
        // Every thing class of the segment with points enough, most points first:
        // a car the merge joined to the road or a wall is still a car.
        let mut things: Vec<(u16, usize)> = votes
            .into_iter()
            .filter(|&(c, n)| is_thing(c) && n >= config.min_points)
            .collect();
        things.sort_unstable_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
        for (class, n) in things {
            let score = n as f32 / points.len() as f32;
            let of_class: Vec<u32> = points
                .iter()
                .copied()
                .filter(|&p| semantic[p as usize] == class)
                .collect();
            let pieces = if typical(class).is_some_and(|size| fits_one_object(&of_class, x, y, size)) {
                vec![of_class]
            } else {
                split_by_gaps(&of_class, x, y, config)
            };
            for piece in pieces {
                let id = instances.len() as u32 + 1;
                for &p in &piece {
                    instance[p as usize] = id;
                }
                instances.push(Instance {
                    id,
                    class,
                    score,
                    points: piece,
                });
            }
        }
    }
    (instance, instances)
}
