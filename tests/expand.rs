//! Region expansion on hand-built scenes: two planes at 90°, a box on a floor.

use std::collections::{HashMap, HashSet};

use lidarflow::cluster::{annotate as expand_frame, ExpandConfig};
use lidarflow::frame::WeakLabel;
use lidarflow::geometry::{annotate, GeometryConfig};
use lidarflow::{Frame, PointCloud};

/// A grid of points on a rectangle spanned by `u` and `v` from `origin`.
fn patch(cloud: &mut PointCloud, origin: [f32; 3], u: [f32; 3], v: [f32; 3], nu: usize, nv: usize, step: f32) {
    for i in 0..nu {
        for j in 0..nv {
            let (a, b) = (i as f32 * step, j as f32 * step);
            cloud.push(
                origin[0] + a * u[0] + b * v[0],
                origin[1] + a * u[1] + b * v[1],
                origin[2] + a * u[2] + b * v[2],
                0.5,
            );
        }
    }
}

/// Points closer than this to an edge of the box may go to the small clusters born at creases.
const MARGIN: f32 = 0.2;

fn run(cloud: PointCloud, weak: Vec<WeakLabel>, config: ExpandConfig) -> Frame {
    let mut f = Frame::new(0, 0, "test", cloud);
    f.weak_labels = weak;
    annotate(&mut f, GeometryConfig::default());
    expand_frame(&mut f, config).unwrap();
    f
}

/// Every point of `members` (away from edges) is in one cluster; returns it.
fn one_cluster(f: &Frame, members: &[usize]) -> u32 {
    let cluster = f.annotations.cluster.as_ref().unwrap();
    let ids: HashSet<u32> = members.iter().map(|&i| cluster[i]).collect();
    assert_eq!(
        ids.len(),
        1,
        "{} points spread over {} clusters",
        members.len(),
        ids.len()
    );
    *ids.iter().next().unwrap()
}

#[test]
fn two_planes_at_ninety_degrees_give_two_clusters_and_labels_spread() {
    let mut c = PointCloud::default();
    // Floor z = -1.5 over x 1..5, y -2..2; wall x = 5 over y -2..2, z -1.5..1.5; 5 cm grid.
    patch(
        &mut c,
        [1.0, -2.0, -1.5],
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        80,
        80,
        0.05,
    );
    let floor_n = c.len();
    patch(
        &mut c,
        [5.0, -2.0, -1.45],
        [0.0, 1.0, 0.0],
        [0.0, 0.0, 1.0],
        80,
        60,
        0.05,
    );
    let interior = |i: usize| if i < floor_n { c.x[i] < 4.8 } else { c.z[i] > -1.25 };
    let floor: Vec<usize> = (0..floor_n).filter(|&i| interior(i)).collect();
    let wall: Vec<usize> = (floor_n..c.len()).filter(|&i| interior(i)).collect();
    let weak = vec![
        WeakLabel {
            point: 10 * 80 + 40,
            class: 9,
        },
        WeakLabel {
            point: (floor_n + 40 * 60 + 30) as u32,
            class: 13,
        },
    ];
    for config in [ExpandConfig::INDOOR, ExpandConfig::OUTDOOR] {
        let f = run(c.clone(), weak.clone(), config);
        let (a, b) = (one_cluster(&f, &floor), one_cluster(&f, &wall));
        assert_ne!(a, b, "floor and wall are separate clusters");
        let pseudo = f.annotations.pseudo_labels.as_ref().unwrap();
        assert!(
            floor.iter().all(|&i| pseudo[i] == 9) && wall.iter().all(|&i| pseudo[i] == 13),
            "labels spread over their plane"
        );
        let stats = &f.annotations.clusters[a as usize - 1];
        assert_eq!(stats.label, 9);
        assert!(stats.size as usize >= floor.len());
        assert!(
            (stats.mean_normal[2] - 1.0).abs() < 0.01,
            "the floor faces up: {:?}",
            stats.mean_normal
        );
        assert!(
            stats.principal_sd[2] < 1e-3 && stats.principal_sd[0] > 0.9,
            "flat and wide: {:?}",
            stats.principal_sd
        );
    }
}

#[test]
fn a_box_on_a_floor_gives_one_cluster_per_face() {
    let mut c = PointCloud::default();
    let mut faces: Vec<(usize, usize)> = Vec::new();
    let mut add = |c: &mut PointCloud, o: [f32; 3], u: [f32; 3], v: [f32; 3], nu: usize, nv: usize| {
        let s = c.len();
        patch(c, o, u, v, nu, nv, 0.04);
        faces.push((s, c.len()));
    };
    // Floor z = -1.6 (x 2..8, y -3..3) with a 1 m box standing on it at x 4..5, y -0.5..0.5.
    add(&mut c, [2.0, -3.0, -1.6], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], 150, 150);
    add(&mut c, [4.0, -0.5, -0.6], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], 26, 26); // top
    add(&mut c, [4.0, -0.5, -1.6], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], 26, 26); // x = 4 face
    add(&mut c, [5.0, -0.5, -1.6], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], 26, 26); // x = 5 face
    add(&mut c, [4.0, -0.5, -1.6], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0], 26, 26); // y = -0.5 face
    add(&mut c, [4.0, 0.5, -1.6], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0], 26, 26); // y = 0.5 face
                                                                             // Drop floor points under the box.
    let keep: Vec<usize> = (0..c.len())
        .filter(|&i| i >= faces[0].1 || !(c.x[i] > 4.0 && c.x[i] < 5.0 && c.y[i] > -0.5 && c.y[i] < 0.5))
        .collect();
    let mut cloud = PointCloud::default();
    let mut new_index = HashMap::new();
    for &i in &keep {
        new_index.insert(i, cloud.len());
        cloud.push(c.x[i], c.y[i], c.z[i], 0.5);
    }
    let f = run(cloud.clone(), Vec::new(), ExpandConfig::INDOOR);
    let away = |i: usize, edge: f32| {
        let (x, y, z) = (cloud.x[i], cloud.y[i], cloud.z[i]);
        let near_box = x > 4.0 - edge && x < 5.0 + edge && y > -0.5 - edge && y < 0.5 + edge;
        let box_edge = [x - 4.0, 5.0 - x, y + 0.5, 0.5 - y, z + 1.6, -0.6 - z]
            .iter()
            .filter(|d| d.abs() < edge)
            .count();
        (z < -1.59 && !near_box) || (z >= -1.59 && box_edge <= 1)
    };
    let mut clusters = HashSet::new();
    for &(s, e) in &faces {
        let members: Vec<usize> = (s..e)
            .filter_map(|i| new_index.get(&i).copied())
            .filter(|&i| away(i, MARGIN))
            .collect();
        assert!(!members.is_empty());
        assert!(
            clusters.insert(one_cluster(&f, &members)),
            "each face has its own cluster"
        );
    }
    assert_eq!(clusters.len(), 6);
}

#[test]
fn expand_needs_the_geometry_stage() {
    let mut f = Frame::new(0, 0, "test", PointCloud::default());
    let err = expand_frame(&mut f, ExpandConfig::OUTDOOR).unwrap_err().to_string();
    assert!(err.contains("put a `geometry` node before `expand`"), "{err}");
}
