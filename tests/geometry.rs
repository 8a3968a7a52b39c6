//! The octree against brute force, and normals against surfaces with known normals.

use std::collections::BTreeSet;

use lidarflow::geometry::{brute_knn, dist2, surface, KBest, Octree, FLAG_FEW, FLAG_LINE, FLAG_POINT};
use lidarflow::PointCloud;
use proptest::prelude::*;

fn cloud(points: &[[f32; 3]]) -> PointCloud {
    let mut c = PointCloud::default();
    for p in points {
        c.push(p[0], p[1], p[2], 0.0);
    }
    c
}

fn tree(points: &[[f32; 3]], bucket: usize) -> Octree {
    let c = cloud(points);
    Octree::build(&c.x, &c.y, &c.z, bucket)
}

/// Every single query, the whole graph and radius search equal brute force.
fn check_all(points: &[[f32; 3]], k: usize, bucket: usize, radius: f32) -> Result<(), TestCaseError> {
    let t = tree(points, bucket);
    let mut best = KBest::new(k);
    let graph = t.knn_graph(k);
    let kk = k.min(points.len());
    prop_assert_eq!(graph.k, kk);
    let mut found = Vec::new();
    for (i, q) in points.iter().enumerate() {
        let want = brute_knn(points, *q, k);
        t.knn(*q, k, &mut best);
        let got: Vec<(f32, u32)> = best.sq_dists().zip(best.indices()).collect();
        prop_assert_eq!(&got, &want, "query {} k {}", i, k);
        let row: Vec<(f32, u32)> = (0..kk)
            .map(|j| (graph.sq_dists[i * kk + j], graph.indices[i * kk + j]))
            .collect();
        prop_assert_eq!(&row, &want, "graph row {}", i);
        t.radius(*q, radius, &mut found);
        let got: BTreeSet<u32> = found.iter().copied().collect();
        prop_assert_eq!(got.len(), found.len(), "radius results are distinct");
        let want: BTreeSet<u32> = (0..points.len() as u32)
            .filter(|&j| dist2(points[j as usize], *q) <= radius * radius)
            .collect();
        prop_assert_eq!(got, want, "radius query {}", i);
    }
    Ok(())
}

fn points(scale: f32, n: std::ops::Range<usize>) -> impl Strategy<Value = Vec<[f32; 3]>> {
    proptest::collection::vec(
        proptest::array::uniform3(-1.0f32..1.0).prop_map(move |p| p.map(|v| v * scale)),
        n,
    )
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 96, ..ProptestConfig::default() })]

    #[test]
    fn random_clouds_match_brute_force(pts in points(10.0, 1..300), k in 1usize..40, bucket in 1usize..40, r in 0.1f32..4.0) {
        check_all(&pts, k, bucket, r)?;
    }

    #[test]
    fn tiny_and_huge_coordinates(pts in points(1e-3, 1..120), big in points(2e4, 1..120), offset in -1e5f32..1e5, k in 1usize..20) {
        check_all(&pts, k, 8, 5e-4)?;
        // A far-away scene: large coordinates, metre-scale structure.
        let shifted: Vec<[f32; 3]> = big.iter().map(|p| [p[0] * 1e-4 + offset, p[1] * 1e-4 - offset, p[2] * 1e-4]).collect();
        check_all(&shifted, k, 8, 1.0)?;
    }

    #[test]
    fn duplicates_and_k_beyond_n(pool in points(5.0, 1..12), picks in proptest::collection::vec(0usize..12, 1..150), k in 1usize..200) {
        let pts: Vec<[f32; 3]> = picks.iter().map(|&i| pool[i % pool.len()]).collect();
        check_all(&pts, k, 4, 1.0)?;
    }

    #[test]
    fn planar_and_collinear_sets(uv in proptest::collection::vec((-5.0f32..5.0, -5.0f32..5.0), 2..200), k in 1usize..24) {
        let plane: Vec<[f32; 3]> = uv.iter().map(|&(u, v)| [u, v, 0.5 * u - 0.25 * v + 1.0]).collect();
        check_all(&plane, k, 6, 0.8)?;
        let line: Vec<[f32; 3]> = uv.iter().map(|&(u, _)| [u, 2.0 * u, -u]).collect();
        check_all(&line, k, 6, 0.8)?;
    }
}

#[test]
fn all_points_equal_and_empty() {
    let same = vec![[1.5f32, -2.0, 3.0]; 70];
    check_all(&same, 16, 8, 0.1).unwrap();
    check_all(&same, 100, 8, 0.0).unwrap();
    let empty = tree(&[], 8);
    assert_eq!(empty.knn_graph(16).k, 0);
    let mut out = vec![1];
    empty.radius([0.0; 3], 1.0, &mut out);
    assert!(out.is_empty());
}

fn angle_deg(a: [f32; 3], b: [f32; 3]) -> f32 {
    let d = (a[0] * b[0] + a[1] * b[1] + a[2] * b[2]).abs().min(1.0);
    d.acos().to_degrees()
}

fn normals_of(points: &[[f32; 3]], k: usize) -> lidarflow::geometry::Surface {
    let c = cloud(points);
    let t = Octree::build(&c.x, &c.y, &c.z, 16);
    surface(&c, &t.knn_graph(k), k, [0.0; 3])
}

#[test]
fn normals_of_sampled_planes_within_half_a_degree() {
    // Tolerance: 0.5° on noise-free samples (the closed-form solver is exact to ~1e-6 rad here).
    for (i, n) in [[0.0f32, 0.0, 1.0], [1.0, 1.0, 0.3], [0.2, -0.9, 0.4]]
        .into_iter()
        .enumerate()
    {
        let len = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        let n = n.map(|v| v / len);
        // Two in-plane axes.
        let a = if n[0].abs() < 0.9 {
            [1.0, 0.0, 0.0]
        } else {
            [0.0, 1.0, 0.0]
        };
        let u = [
            n[1] * a[2] - n[2] * a[1],
            n[2] * a[0] - n[0] * a[2],
            n[0] * a[1] - n[1] * a[0],
        ];
        let ul = (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt();
        let u = u.map(|v| v / ul);
        let v = [
            n[1] * u[2] - n[2] * u[1],
            n[2] * u[0] - n[0] * u[2],
            n[0] * u[1] - n[1] * u[0],
        ];
        let origin = [5.0 + i as f32, -3.0, -1.7];
        let pts: Vec<[f32; 3]> = (0..900)
            .map(|j| {
                let (s, t) = ((j % 30) as f32 * 0.1 + 0.013 * (j / 30) as f32, (j / 30) as f32 * 0.1);
                [
                    origin[0] + s * u[0] + t * v[0],
                    origin[1] + s * u[1] + t * v[1],
                    origin[2] + s * u[2] + t * v[2],
                ]
            })
            .collect();
        let s = normals_of(&pts, 16);
        for (j, p) in pts.iter().enumerate() {
            assert_eq!(s.flags[j], 0);
            assert!(
                angle_deg(s.normals[j], n) < 0.5,
                "plane {i} point {j}: {:?} vs {n:?}",
                s.normals[j]
            );
            assert!(s.curvature[j] < 1e-3, "a plane is flat: {}", s.curvature[j]);
            // Oriented toward the sensor at the origin.
            let to_sensor = [-p[0], -p[1], -p[2]];
            assert!(s.normals[j].iter().zip(to_sensor).map(|(a, b)| a * b).sum::<f32>() >= 0.0);
        }
    }
}

#[test]
fn normals_of_spheres_and_cylinders_are_radial_within_three_degrees() {
    // Tolerance 3°: 16 neighbours on a curved surface of radius 2 m sampled at ~5 cm fit a plane
    // tilted by at most the angle the neighbourhood subtends.
    let (c, r) = ([10.0f32, 2.0, 0.5], 2.0f32);
    // Fibonacci sampling: evenly spread, so every neighbourhood is a near-symmetric cap.
    let n = 8000;
    let golden = std::f32::consts::PI * (3.0 - 5f32.sqrt());
    let sphere: Vec<[f32; 3]> = (0..n)
        .map(|i| {
            let z = 1.0 - 2.0 * (i as f32 + 0.5) / n as f32;
            let ring = (1.0 - z * z).sqrt();
            let th = golden * i as f32;
            [c[0] + r * ring * th.cos(), c[1] + r * ring * th.sin(), c[2] + r * z]
        })
        .collect();
    let s = normals_of(&sphere, 16);
    let mut worst = 0.0f32;
    for (j, p) in sphere.iter().enumerate() {
        let radial = [(p[0] - c[0]) / r, (p[1] - c[1]) / r, (p[2] - c[2]) / r];
        worst = worst.max(angle_deg(s.normals[j], radial));
    }
    assert!(worst < 3.0, "sphere: worst {worst}°");
    assert!(
        s.curvature.iter().all(|&k| k > 0.0 && k < 0.1),
        "a sphere is slightly curved"
    );

    let mut cylinder = Vec::new();
    for i in 0..200 {
        for h in 0..40 {
            let th = i as f32 / 200.0 * std::f32::consts::TAU;
            cylinder.push([-4.0 + 1.5 * th.cos(), 7.0 + 1.5 * th.sin(), -1.0 + h as f32 * 0.05]);
        }
    }
    let s = normals_of(&cylinder, 16);
    for (j, p) in cylinder.iter().enumerate() {
        let radial = [(p[0] + 4.0) / 1.5, (p[1] - 7.0) / 1.5, 0.0];
        assert!(angle_deg(s.normals[j], radial) < 3.0, "cylinder point {j}");
    }
}

#[test]
fn degenerate_neighbourhoods_are_flagged_not_nan() {
    let dup = vec![[1.0f32, 2.0, 3.0]; 20];
    let s = normals_of(&dup, 16);
    assert!(s.flags.iter().all(|&f| f == FLAG_POINT));
    let line: Vec<[f32; 3]> = (0..40).map(|i| [i as f32 * 0.1, i as f32 * 0.2, 1.0]).collect();
    let s = normals_of(&line, 8);
    for n in &s.normals {
        let along = (n[0] * 0.1 + n[1] * 0.2) / (0.05f32).sqrt();
        assert!(along.abs() < 1e-4, "the normal of a line is perpendicular to it: {n:?}");
    }
    assert!(s.flags.iter().all(|&f| f == FLAG_LINE));
    let two = [[0.0f32, 0.0, 0.0], [1.0, 0.0, 0.0]];
    let s = normals_of(&two, 16);
    assert!(s.flags.iter().all(|&f| f == FLAG_FEW));
    for s in [normals_of(&dup, 16), normals_of(&line, 8), s] {
        assert!(s.normals.iter().flatten().chain(&s.curvature).all(|v| v.is_finite()));
    }
}
