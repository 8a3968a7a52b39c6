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
/// Cell side and reach of the coarse ground grid, for far objects: between
/// far scan lines the fine grid's 1 m cells hold no ground within 3 m.
pub const COARSE_GROUND: (f32, i32) = (5.0, 2);

/// The groups of the points `among` (indices into `points`) that are shaped
/// like a car: the points between [`LIFT`] and [`CEILING`] above the ground
/// under them (from `ground`, else from `coarse`, a grid of
/// [`COARSE_GROUND`]), grouped where their bird's-eye cells of side `cell`
/// touch, kept where the group has `min_points` points, its footprint along
/// its principal axes fits [`LENGTH`] and [`WIDTH`] and its top lies within
/// [`TOP`] of the ground. Largest group first.
pub fn car_shaped(
    points: &PointCloud,
    among: &[u32],
    ground: &GroundGrid,
    coarse: &GroundGrid,
    cell: f32,
    min_points: usize,
) -> Vec<Vec<u32>> {
    let p = points;
    // Looked up once per cell of the fine grid: its points share their height.
    // The coarse grid's cells must hold whole fine cells for that.
    debug_assert_eq!(coarse.cell() % ground.cell(), 0.0, "coarse cells of whole fine cells");
    let mut ground_of_cell: FxHashMap<(i32, i32), Option<f32>> = FxHashMap::default();
    let mut ground_at = |x: f32, y: f32| {
        let key = (cell_index(x, ground.cell()), cell_index(y, ground.cell()));
        *ground_of_cell
            .entry(key)
            .or_insert_with(|| ground.height_near(x, y).or_else(|| coarse.height_near(x, y)))
    };
    let standing: Vec<u32> = among
        .iter()
        .copied()
        .filter(|&i| {
            let i = i as usize;
            ground_at(p.x[i], p.y[i]).is_some_and(|g| (LIFT..CEILING).contains(&(p.z[i] - g)))
        })
        .collect();
    touching_groups(&standing, &p.x, &p.y, cell)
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
        let groups = car_shaped(&cloud, &all, &ground, &ground, 0.3, 5);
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
        assert!(car_shaped(&cloud, &among, &ground, &ground, 0.3, 5).is_empty());
    }
}
