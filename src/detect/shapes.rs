//! Car-shaped groups found by geometry alone. The weak network calls many far
//! cars of a few dozen points something else (pole, vegetation, building), in
//! whole or in part, so no object holds them or one holds only a few of their
//! points (docs/results.md). The classic LiDAR pipeline finds them anyway: the
//! points standing above the ground, grouped where their bird's-eye cells
//! touch, kept where a group's footprint and height fit a car seen whole or
//! in part. A wall, a hedge or a tree is longer or taller than that; a pole or
//! a trunk is narrower.

use rustc_hash::FxHashMap;

use super::cells::{cell_index, touching_groups};
use super::ground::GroundGrid;
use super::instances::{centre_of, principal_extents};
use crate::frame::PointCloud;

/// Points this little above the ground, metres, are ground (its roughness, a kerb).
const LIFT: f32 = 0.3;
/// Points this high above the ground, metres, are above any car (canopies,
/// façades, signs) and are left out, so a car under a tree still stands alone.
const CEILING: f32 = 2.5;
/// The longer side of a car-shaped footprint, metres: from a car seen end on
/// (its width) to a long estate car, with the fit's slack.
const LENGTH: [f32; 2] = [1.0, 5.5];
/// The most the shorter side may measure, metres.
const WIDTH: f32 = 2.5;
/// The top of a car-shaped group above the ground, metres.
const TOP: [f32; 2] = [0.8, 2.2];
/// The longest gap along the line of sight, metres, that a car-shaped group
/// spans. Far away a car's bonnet (and a van's roof) lies too flat for the
/// scan lines to hit it, so its points come in two rows: the front face low
/// down and the windscreen a bonnet's length behind. The 0.3 m cells alone
/// split them, and the box of the windscreen row, grown to a car's length
/// from its own near side, stood 1.3 m too far (docs/results.md).
pub const BRIDGE: f32 = 1.7;
/// Cell side and reach of the coarse ground grids, read in turn where the
/// fine one knows no ground: between far scan lines its 1 m cells hold no
/// ground within 3 m, and beyond 60 m the ground lines lie tens of metres
/// apart, so a car there may have no ground within 10 m either. The 40 m
/// grid found the ground for 43 of the 57 cars of seed 100 that no box
/// touched (docs/results.md).
pub const COARSE_GROUND: [(f32, i32); 2] = [(5.0, 2), (40.0, 1)];

/// The groups of the points `among` (indices into `points`) that are shaped
/// like a car: the points between [`LIFT`] and [`CEILING`] above the ground
/// under them (from `ground`, else from the first of the `coarse` grids, as
/// [`COARSE_GROUND`] gives them, that knows it), grouped where their bird's-eye cells of side `cell`
/// touch, groups in line along the line of sight less than [`BRIDGE`] apart
/// joined where the union still fits a car's length ([`bridged_along_rays`]),
/// kept where the group has `min_points` points, its footprint along
/// its principal axes fits [`LENGTH`] and [`WIDTH`] and its top lies within
/// [`TOP`] of the ground. Largest group first.
pub fn car_shaped(
    points: &PointCloud,
    among: &[u32],
    ground: &GroundGrid,
    coarse: &[GroundGrid],
    cell: f32,
    min_points: usize,
) -> Vec<Vec<u32>> {
    let p = points;
    // Looked up once per cell of the fine grid: its points share their height.
    // The coarse grids' cells must hold whole fine cells for that.
    debug_assert!(
        coarse.iter().all(|c| c.cell() % ground.cell() == 0.0),
        "coarse cells of whole fine cells"
    );
    let mut ground_of_cell: FxHashMap<(i32, i32), Option<f32>> = FxHashMap::default();
    let mut ground_at = |x: f32, y: f32| {
        let key = (cell_index(x, ground.cell()), cell_index(y, ground.cell()));
        *ground_of_cell.entry(key).or_insert_with(|| {
            std::iter::once(ground)
                .chain(coarse)
                .find_map(|grid| grid.height_near(x, y))
        })
    };
    let standing: Vec<u32> = among
        .iter()
        .copied()
        .filter(|&i| {
            let i = i as usize;
            ground_at(p.x[i], p.y[i]).is_some_and(|g| (LIFT..CEILING).contains(&(p.z[i] - g)))
        })
        .collect();
    bridged_along_rays(touching_groups(&standing, &p.x, &p.y, cell), p, cell)
        .into_iter()
        .take_while(|group| group.len() >= min_points)
        .filter(|group| {
            let (cx, cy) = centre_of(group, &p.x, &p.y);
            let Some(g) = ground_at(cx, cy) else { return false };
            // Most groups (façades, hedges, tree rows) are far too large: the
            // bounding rectangle and the top rule them out cheaply.
            let (mut lo, mut hi, mut top) = ([f32::MAX; 2], [f32::MIN; 2], f32::MIN);
            for &i in group {
                let i = i as usize;
                lo = [lo[0].min(p.x[i]), lo[1].min(p.y[i])];
                hi = [hi[0].max(p.x[i]), hi[1].max(p.y[i])];
                top = top.max(p.z[i]);
            }
            let diagonal = (hi[0] - lo[0]).hypot(hi[1] - lo[1]);
            if diagonal > LENGTH[1].hypot(WIDTH) || !(TOP[0]..=TOP[1]).contains(&(top - g)) {
                return false;
            }
            // The principal axes, not the fit's yaw search: this runs for every small group.
            let (long, short) = principal_extents(group, &p.x, &p.y);
            (LENGTH[0]..=LENGTH[1]).contains(&long) && short <= WIDTH
        })
        .collect()
}

/// Where a group lies seen from the sensor: its azimuths (radians, as
/// offsets from `mid`, so a group behind the sensor does not wrap) and ranges.
#[derive(Debug, Clone, Copy)]
struct Sight {
    mid: f32,
    azimuth: [f32; 2],
    range: [f32; 2],
}

impl Sight {
    fn of(group: &[u32], p: &PointCloud) -> Self {
        let first = group[0] as usize;
        let mid = p.y[first].atan2(p.x[first]);
        let (mut azimuth, mut range) = ([f32::MAX, f32::MIN], [f32::MAX, f32::MIN]);
        for &i in group {
            let i = i as usize;
            let a = wrapped(p.y[i].atan2(p.x[i]) - mid);
            let r = p.x[i].hypot(p.y[i]);
            azimuth = [azimuth[0].min(a), azimuth[1].max(a)];
            range = [range[0].min(r), range[1].max(r)];
        }
        Self { mid, azimuth, range }
    }

    /// The azimuths of `self` in the frame of `other`'s `mid`.
    fn azimuth_from(&self, other: &Sight) -> [f32; 2] {
        let shift = wrapped(self.mid - other.mid);
        [self.azimuth[0] + shift, self.azimuth[1] + shift]
    }

    fn union(&self, other: &Sight) -> Sight {
        let a = other.azimuth_from(self);
        Sight {
            mid: self.mid,
            azimuth: [self.azimuth[0].min(a[0]), self.azimuth[1].max(a[1])],
            range: [self.range[0].min(other.range[0]), self.range[1].max(other.range[1])],
        }
    }

    /// Across and along the line of sight, metres, at the group's near range.
    fn extents(&self) -> (f32, f32) {
        (
            (self.azimuth[1] - self.azimuth[0]) * self.range[0],
            self.range[1] - self.range[0],
        )
    }
}

/// An angle in (−π, π].
fn wrapped(a: f32) -> f32 {
    use std::f32::consts::{PI, TAU};
    let a = a.rem_euclid(TAU);
    if a > PI {
        a - TAU
    } else {
        a
    }
}

/// `groups` (largest first) with those in line along the line of sight
/// joined: groups whose azimuths overlap (within a `cell` across) and whose
/// ranges lie less than [`BRIDGE`] apart, nearest pairs first, each union
/// kept only while it stays within a car's length ([`LENGTH`]) both across
/// and along the line of sight. Largest group first again, ties by first point.
fn bridged_along_rays(groups: Vec<Vec<u32>>, p: &PointCloud, cell: f32) -> Vec<Vec<u32>> {
    if groups.len() < 2 {
        return groups;
    }
    let sights: Vec<Sight> = groups.iter().map(|g| Sight::of(g, p)).collect();
    // Candidate pairs by azimuth: sorted by their lowest azimuth, each pair
    // compared in its own frame. Pairs across azimuth ±π, straight behind the
    // sensor, are not found; the cost of that is a car there split in two.
    let mut order: Vec<usize> = (0..groups.len()).collect();
    let start = |i: usize| sights[i].mid + sights[i].azimuth[0];
    order.sort_by(|&a, &b| start(a).total_cmp(&start(b)));
    let mut pairs: Vec<(f32, usize, usize)> = Vec::new();
    for (k, &i) in order.iter().enumerate() {
        let (a, near) = (sights[i], sights[i].range[0].max(1.0));
        let slack = cell / near;
        let reach = sights[i].mid + a.azimuth[1] + slack;
        for &j in &order[k + 1..] {
            if start(j) > reach {
                break;
            }
            let b = sights[j].azimuth_from(&a);
            let overlap = b[0] <= a.azimuth[1] + slack && a.azimuth[0] <= b[1] + slack;
            let gap = (sights[j].range[0] - a.range[1]).max(a.range[0] - sights[j].range[1]);
            if overlap && gap < BRIDGE {
                pairs.push((gap, i.min(j), i.max(j)));
            }
        }
    }
    if pairs.is_empty() {
        return groups;
    }
    pairs.sort_by(|a, b| a.0.total_cmp(&b.0).then((a.1, a.2).cmp(&(b.1, b.2))));
    // Joined sets as a forest of group indices, each root holding its union's sight.
    let mut parent: Vec<usize> = (0..groups.len()).collect();
    let mut sight = sights;
    let root = |parent: &mut Vec<usize>, mut x: usize| {
        while parent[x] != x {
            parent[x] = parent[parent[x]];
            x = parent[x];
        }
        x
    };
    for (_, i, j) in pairs {
        let (ri, rj) = (root(&mut parent, i), root(&mut parent, j));
        if ri == rj {
            continue;
        }
        let joined = sight[ri].union(&sight[rj]);
        let (across, along) = joined.extents();
        if across <= LENGTH[1] && along <= LENGTH[1] {
            let (keep, gone) = (ri.min(rj), ri.max(rj));
            parent[gone] = keep;
            sight[keep] = joined;
        }
    }
    let mut joined: Vec<Vec<u32>> = vec![Vec::new(); groups.len()];
    for (i, group) in groups.into_iter().enumerate() {
        let r = root(&mut parent, i);
        joined[r].extend(group);
    }
    let mut joined: Vec<Vec<u32>> = joined.into_iter().filter(|g| !g.is_empty()).collect();
    for group in &mut joined {
        group.sort_unstable();
    }
    joined.sort_by_key(|group| (std::cmp::Reverse(group.len()), group[0]));
    joined
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame::ClassTable;
    use crate::rng::Rng;

    /// A cloud of flat ground (class `road`) over 40 × 40 m and the given
    /// objects, each `(centre x, centre y, length, width, height)` on the
    /// ground, sampled on its surface: the indices of each object's points.
    fn scene(objects: &[(f32, f32, f32, f32, f32)]) -> (PointCloud, Vec<u16>, Vec<Vec<u32>>) {
        let mut rng = Rng::new(5, 0);
        let mut cloud = PointCloud::default();
        let mut semantic = Vec::new();
        let push = |cloud: &mut PointCloud, x: f32, y: f32, z: f32| {
            cloud.x.push(x);
            cloud.y.push(y);
            cloud.z.push(z);
            cloud.intensity.push(0.0);
        };
        for _ in 0..20_000 {
            push(
                &mut cloud,
                rng.range(-20.0, 20.0),
                rng.range(-20.0, 20.0),
                rng.range(-0.05, 0.05),
            );
        }
        semantic.resize(cloud.x.len(), 1);
        let mut members = Vec::new();
        for &(cx, cy, l, w, h) in objects {
            let first = cloud.x.len() as u32;
            // The face towards the sensor at the origin (x below the centre), from 0.4 m up, and the top.
            for _ in 0..300 {
                push(
                    &mut cloud,
                    cx - 0.5 * l,
                    cy + rng.range(-0.5 * w, 0.5 * w),
                    rng.range(0.4, h),
                );
                push(
                    &mut cloud,
                    cx + rng.range(-0.5 * l, 0.5 * l),
                    cy + rng.range(-0.5 * w, 0.5 * w),
                    h,
                );
            }
            members.push((first..cloud.x.len() as u32).collect());
        }
        semantic.resize(cloud.x.len(), 2);
        (cloud, semantic, members)
    }

    fn classes() -> ClassTable {
        ClassTable::new([("road", [0, 0, 0], false), ("building", [0, 0, 0], false)])
    }

    #[test]
    fn a_car_sized_box_is_found_and_a_wall_a_pole_and_a_tree_are_not() {
        let car = (10.0, 0.0, 4.2, 1.8, 1.5);
        let wall = (-10.0, 5.0, 12.0, 0.4, 2.0);
        let pole = (5.0, 12.0, 0.2, 0.2, 2.0);
        let hedge_too_tall = (-5.0, -12.0, 3.0, 1.5, 2.4);
        let (cloud, semantic, members) = scene(&[car, wall, pole, hedge_too_tall]);
        let ground = GroundGrid::new(&cloud.x, &cloud.y, &cloud.z, &semantic, &classes());
        let all: Vec<u32> = (0..cloud.x.len() as u32).collect();
        let groups = car_shaped(&cloud, &all, &ground, &[], 0.3, 5);
        assert_eq!(
            groups.len(),
            1,
            "only the car is car-shaped: {:?}",
            groups.iter().map(Vec::len).collect::<Vec<_>>()
        );
        // Every point of the car, and none of the ground's.
        assert_eq!(groups[0], members[0]);
    }

    #[test]
    fn only_the_given_points_are_grouped() {
        let (cloud, semantic, members) = scene(&[(10.0, 0.0, 4.2, 1.8, 1.5)]);
        let ground = GroundGrid::new(&cloud.x, &cloud.y, &cloud.z, &semantic, &classes());
        let taken: std::collections::HashSet<u32> = members[0].iter().copied().collect();
        let among: Vec<u32> = (0..cloud.x.len() as u32).filter(|i| !taken.contains(i)).collect();
        assert!(car_shaped(&cloud, &among, &ground, &[], 0.3, 5).is_empty());
    }

    #[test]
    fn groups_in_line_along_the_line_of_sight_join_while_a_car_long() {
        let mut cloud = PointCloud::default();
        let row = |cloud: &mut PointCloud, from: [f32; 2], to: [f32; 2], points: usize| {
            let first = cloud.x.len() as u32;
            for k in 0..points {
                let t = k as f32 / (points - 1) as f32;
                cloud.x.push(from[0] + t * (to[0] - from[0]));
                cloud.y.push(from[1] + t * (to[1] - from[1]));
                cloud.z.push(1.0);
                cloud.intensity.push(0.0);
            }
            (first..cloud.x.len() as u32).collect::<Vec<u32>>()
        };
        // A car's front face and, a bonnet behind it, its windscreen: one group.
        let face = row(&mut cloud, [30.0, -0.8], [30.0, 0.8], 8);
        let windscreen = row(&mut cloud, [31.3, -0.7], [31.3, 0.7], 7);
        // Beside the face, across the line of sight: apart.
        let beside = row(&mut cloud, [30.0, 5.0], [30.0, 6.6], 8);
        // Two 3 m pieces in line 1.2 m apart: together longer than a car, apart.
        let near = row(&mut cloud, [50.0, 10.0], [53.0, 10.0], 13);
        let far = row(&mut cloud, [54.2, 10.0], [57.2, 10.0], 13);
        let groups = vec![
            near.clone(),
            far.clone(),
            face.clone(),
            beside.clone(),
            windscreen.clone(),
        ];
        let joined = bridged_along_rays(groups, &cloud, 0.3);
        let car: Vec<u32> = face.iter().chain(&windscreen).copied().collect();
        assert_eq!(joined, vec![car, near, far, beside]);
    }
}
