//! The merge stage on hand-built scenes: exact cluster adjacencies against a
//! brute-force count, exactly the pairs above threshold merged, conflicting
//! weak labels kept apart, unclicked segments labelled where the cluster
//! head is sure, and the stage in a frame.

use std::collections::BTreeMap;

use lidarflow::frame::{ClassTable, ClusterStats, Frame, KnnGraph, PointCloud};
use lidarflow::geometry::brute_knn;
use lidarflow::merge::{
    cluster_graph, grow, AbsorbRule, ClusterEdge, ClusterExtras, ClusterGraph, Combine, MergeConfig, Segmentation,
    SimilarityConfig, Term, Thresholds,
};

/// Points on a grid of `step` over a rectangle spanned by `u` and `v` from `origin`, with `normal`.
fn plane(origin: [f32; 3], u: [f32; 3], v: [f32; 3], steps: (usize, usize), step: f32) -> Vec<[f32; 3]> {
    let mut out = Vec::new();
    for i in 0..steps.0 {
        for j in 0..steps.1 {
            let (a, b) = (i as f32 * step, j as f32 * step);
            out.push([0, 1, 2].map(|k| origin[k] + a * u[k] + b * v[k]));
        }
    }
    out
}

/// A cloud of faces, each face its own cluster with its own normal; the k-NN graph by brute force.
fn scene(faces: &[(Vec<[f32; 3]>, [f32; 3])], k: usize) -> (PointCloud, Vec<[f32; 3]>, Vec<u32>, KnnGraph) {
    let mut cloud = PointCloud::default();
    let (mut normals, mut cluster) = (Vec::new(), Vec::new());
    for (id, (points, normal)) in faces.iter().enumerate() {
        for p in points {
            cloud.push(p[0], p[1], p[2], 0.5);
            normals.push(*normal);
            cluster.push(id as u32 + 1);
        }
    }
    let positions: Vec<[f32; 3]> = (0..cloud.len()).map(|i| cloud.position(i)).collect();
    let mut indices = Vec::new();
    let mut sq_dists = Vec::new();
    for p in &positions {
        for (d, j) in brute_knn(&positions, *p, k) {
            indices.push(j);
            sq_dists.push(d);
        }
    }
    (cloud, normals, cluster, KnnGraph { k, indices, sq_dists })
}

/// The adjacencies, counted independently: every k-NN edge between two clusters, either direction.
fn brute_adjacency(cluster: &[u32], knn: &KnnGraph) -> BTreeMap<(u32, u32), u32> {
    let mut out = BTreeMap::new();
    for i in 0..cluster.len() {
        for &j in &knn.indices[i * knn.k..(i + 1) * knn.k] {
            let (a, b) = (cluster[i], cluster[j as usize]);
            if a != b {
                *out.entry((a.min(b), a.max(b))).or_insert(0) += 1;
            }
        }
    }
    out
}

fn adjacency_of(graph: &ClusterGraph) -> BTreeMap<(u32, u32), u32> {
    graph.edges.iter().map(|e| ((e.a, e.b), e.edges)).collect()
}

#[test]
fn two_planes_at_a_crease_are_one_adjacency_with_perpendicular_normals() {
    // Floor z = 0 for x in [-1, 0), wall x = 0 for z in (0, 1]; a third plane 5 m away touches neither.
    let floor = plane([-1.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], (10, 10), 0.1);
    let wall = plane([0.0, 0.0, 0.1], [0.0, 0.0, 1.0], [0.0, 1.0, 0.0], (10, 10), 0.1);
    let far = plane([5.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], (5, 5), 0.1);
    let faces = [
        (floor, [0.0, 0.0, 1.0]),
        (wall, [1.0, 0.0, 0.0]),
        (far, [0.0, 0.0, 1.0]),
    ];
    let (cloud, normals, cluster, knn) = scene(&faces, 8);
    let graph = cluster_graph(&knn, 8, &cluster, 3, &normals, &cloud);
    let want = brute_adjacency(&cluster, &knn);
    assert_eq!(
        want.keys().copied().collect::<Vec<_>>(),
        vec![(1, 2)],
        "the scene as built"
    );
    assert_eq!(adjacency_of(&graph), want);
    let e = graph.edge(2, 1).unwrap();
    assert_eq!(e.mean_cos, 0.0, "the normals across the crease are perpendicular");
    assert!(graph.edge(1, 3).is_none() && graph.edge(2, 3).is_none());
    assert_eq!(graph.incident(3), &[] as &[u32]);
    // Cross edges: each cluster's k-NN edges to the other.
    let out_of = |c: u32| {
        (0..cluster.len())
            .filter(|&i| cluster[i] == c)
            .flat_map(|i| knn.indices[i * 8..(i + 1) * 8].iter())
            .filter(|&&j| cluster[j as usize] != c)
            .count() as u32
    };
    assert_eq!(graph.cross, vec![out_of(1), out_of(2), 0]);
}

#[test]
fn a_box_on_a_floor_touches_the_floor_with_its_sides_only() {
    // A 1 m box standing on a 3 m floor: floor (1), top (2), sides -x (3), +x (4), -y (5), +y (6).
    let s = 0.1;
    let floor: Vec<[f32; 3]> = plane([-1.5, -1.5, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], (31, 31), s)
        .into_iter()
        .filter(|p| !(p[0] > -0.55 && p[0] < 0.55 && p[1] > -0.55 && p[1] < 0.55))
        .collect();
    let top = plane([-0.45, -0.45, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], (10, 10), s);
    let side = |x: f32, dir: [f32; 3]| plane([x, -0.45, 0.05], [0.0, 0.0, 1.0], dir, (9, 10), s);
    let mx = side(-0.5, [0.0, 1.0, 0.0]);
    let px = side(0.5, [0.0, 1.0, 0.0]);
    let sy = |y: f32| plane([-0.45, y, 0.05], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0], (9, 10), s);
    let faces = [
        (floor, [0.0, 0.0, 1.0]),
        (top, [0.0, 0.0, 1.0]),
        (mx, [-1.0, 0.0, 0.0]),
        (px, [1.0, 0.0, 0.0]),
        (sy(-0.5), [0.0, -1.0, 0.0]),
        (sy(0.5), [0.0, 1.0, 0.0]),
    ];
    let (cloud, normals, cluster, knn) = scene(&faces, 8);
    let graph = cluster_graph(&knn, 8, &cluster, 6, &normals, &cloud);
    let got = adjacency_of(&graph);
    assert_eq!(got, brute_adjacency(&cluster, &knn));
    let pairs: Vec<(u32, u32)> = got.keys().copied().collect();
    // Floor with the four sides, the top with the four sides, each side with its two neighbours; never floor and top.
    let want = vec![
        (1, 3),
        (1, 4),
        (1, 5),
        (1, 6),
        (2, 3),
        (2, 4),
        (2, 5),
        (2, 6),
        (3, 5),
        (3, 6),
        (4, 5),
        (4, 6),
    ];
    assert_eq!(pairs, want);
}

fn stats(size: u32, intensity: f32, label: u16) -> ClusterStats {
    ClusterStats {
        size,
        mean_intensity: intensity,
        label,
        ..ClusterStats::default()
    }
}

fn edge(a: u32, b: u32) -> ClusterEdge {
    ClusterEdge {
        a,
        b,
        edges: 4,
        mean_cos: 1.0,
        mean_offset: 0.0,
    }
}

/// `edge` with `edges` k-NN edges across the boundary.
fn edge_of(a: u32, b: u32, edges: u32) -> ClusterEdge {
    ClusterEdge { edges, ..edge(a, b) }
}

/// Colour alone: S = 2·(1 − |Δintensity| / max), the segment's mean against the neighbour.
fn colour_only() -> SimilarityConfig {
    SimilarityConfig {
        terms: vec![Term::Color],
        combine: Combine::Mean,
        semantic_weight: 0.0,
        dilation: 0.1,
        step_scale: 0.05,
    }
}

const PAPER: Thresholds = Thresholds {
    merge: 1.25,
    seed: 1.5,
    absorb: 0,
    absorb_by: AbsorbRule::Edges,
};

#[test]
fn merging_joins_exactly_the_neighbours_above_threshold() {
    // Chain 1 - 2 - 3 - 4, and 2 - 5; equal sizes. From the click on 1:
    // 2: S = 2·(1 − 0.1/1.0) = 1.8, joins and grows on; 3 against {1, 2} (mean 0.95):
    // S = 2·(1 − 0.25/0.95) = 1.47, joins but grows no further; 5: S = 0.42, stays out;
    // 4 (0.1 beside 0.7: S = 0.29) starts its own segment.
    let graph = ClusterGraph::from_edges(
        5,
        vec![edge(1, 2), edge(2, 3), edge(3, 4), edge(2, 5)],
        vec![4, 12, 8, 4, 4],
    );
    let clusters = [
        stats(10, 1.0, 9),
        stats(10, 0.9, 0),
        stats(10, 0.7, 0),
        stats(10, 0.1, 0),
        stats(10, 0.2, 0),
    ];
    let extras = [ClusterExtras::default(); 5];
    let s = grow(&graph, &clusters, &extras, None, &colour_only(), PAPER);
    assert_eq!(s.of_cluster, vec![1, 1, 1, 2, 3]);
    assert_eq!(s.labels, vec![9, 0, 0]);
    // Raise Condition 3 above 1.47 and cluster 3 stays out; lower Condition 4 below it and 4 still stays out.
    let strict = Thresholds {
        merge: 1.5,
        seed: 1.6,
        ..PAPER
    };
    let s = grow(&graph, &clusters, &extras, None, &colour_only(), strict);
    assert_eq!(s.of_cluster, vec![1, 1, 2, 3, 4]);
    // No merge (training's ablation): every cluster alone, the click's label on its own cluster only.
    let s = grow(
        &graph,
        &clusters,
        &extras,
        None,
        &colour_only(),
        MergeConfig::none().thresholds,
    );
    assert_eq!(s.of_cluster, vec![1, 2, 3, 4, 5]);
    assert_eq!(s.labels, vec![9, 0, 0, 0, 0]);
}

#[test]
fn clusters_with_conflicting_weak_labels_stay_apart() {
    // 1 (road) and 2 (sidewalk) look the same (S = 2) and touch; 3 touches both.
    let graph = ClusterGraph::from_edges(3, vec![edge(1, 2), edge(1, 3), edge(2, 3)], vec![8, 8, 8]);
    let clusters = [stats(10, 0.5, 9), stats(10, 0.5, 11), stats(10, 0.5, 0)];
    let extras = [ClusterExtras::default(); 3];
    let s = grow(&graph, &clusters, &extras, None, &colour_only(), PAPER);
    assert_ne!(
        s.of_cluster[0], s.of_cluster[1],
        "two clicks of different classes never merge"
    );
    assert_eq!(
        s.of_cluster[2], s.of_cluster[0],
        "the unlabelled cluster joins the first click's segment"
    );
    assert_eq!(s.labels, vec![9, 11]);
    // The same clicks of one class do merge.
    let same = [stats(10, 0.5, 9), stats(10, 0.5, 9), stats(10, 0.5, 0)];
    let s = grow(&graph, &same, &extras, None, &colour_only(), PAPER);
    assert_eq!(s.of_cluster, vec![1, 1, 1]);
}

#[test]
fn unclicked_segments_take_the_class_their_clusters_agree_on_when_sure_enough() {
    // Segment 1 holds a click (class 9); segment 2 is clusters 2 (30 points)
    // and 3 (10 points); segment 3 is cluster 4 alone. Two classes, ids 1 and 2.
    let unlabelled = Segmentation {
        of_cluster: vec![1, 2, 2, 3],
        labels: vec![9, 0, 0],
    };
    let clusters = [
        stats(5, 0.5, 9),
        stats(30, 0.5, 0),
        stats(10, 0.5, 0),
        stats(20, 0.5, 0),
    ];
    let classes = vec![vec![0.0, 1.0], vec![0.75, 0.25], vec![0.5, 0.5], vec![0.625, 0.375]];
    // Segment 2: (30 · 0.75 + 10 · 0.5) / 40 = 0.6875 for class 1; segment 3: 0.625 for class 1.
    let mut sure = unlabelled.clone();
    assert_eq!(sure.label_confident(&clusters, &classes, 0.6875), 1);
    assert_eq!(
        sure.labels,
        vec![9, 1, 0],
        "the click stays; 0.6875 passes, 0.625 does not"
    );
    let mut loose = unlabelled.clone();
    assert_eq!(loose.label_confident(&clusters, &classes, 0.6), 2);
    assert_eq!(loose.labels, vec![9, 1, 1]);
    let mut strict = unlabelled;
    assert_eq!(
        strict.label_confident(&clusters, &classes, 0.69),
        0,
        "0.6875 is under 0.69"
    );
    assert_eq!(strict.labels, vec![9, 0, 0]);
}

#[test]
fn fragments_below_the_absorb_size_join_the_neighbour_they_touch_most() {
    // 3 (2 points) looks like neither 1 nor 2, and shares 7 edges with 2 and 3 with 1.
    let graph = ClusterGraph::from_edges(3, vec![edge_of(1, 3, 3), edge_of(2, 3, 7)], vec![3, 7, 10]);
    let clusters = [stats(40, 1.0, 0), stats(40, 0.5, 0), stats(2, 0.01, 0)];
    let extras = [ClusterExtras::default(); 3];
    let keep = grow(&graph, &clusters, &extras, None, &colour_only(), PAPER);
    assert_eq!(
        keep.of_cluster,
        vec![1, 2, 3],
        "no absorption: the fragment stands alone"
    );
    let absorb = Thresholds { absorb: 5, ..PAPER };
    let s = grow(&graph, &clusters, &extras, None, &colour_only(), absorb);
    assert_eq!(s.of_cluster, vec![1, 2, 2]);
    // A fragment holding a click never joins a segment of another class: the
    // most-touched neighbour holds road, so the sidewalk click stays apart.
    let clicked = [stats(40, 1.0, 0), stats(40, 0.5, 9), stats(2, 0.01, 11)];
    let s = grow(&graph, &clicked, &extras, None, &colour_only(), absorb);
    assert_ne!(s.of_cluster[2], s.of_cluster[1]);
    assert_eq!(s.labels[s.of_cluster[1] as usize - 1], 9);
    assert_eq!(s.labels[s.of_cluster[2] as usize - 1], 11);
}

#[test]
fn a_fragment_that_joined_another_still_too_small_goes_again() {
    // 2 (1 point) touches 3 (2 points) most and 1 (40 points) once; 3 touches
    // only 2. Smallest first, 2 joins 3; the pair (3 points) is still under 5,
    // and 3 has no other neighbour, so the next pass takes 2's edge to 1.
    let graph = ClusterGraph::from_edges(3, vec![edge_of(1, 2, 1), edge_of(2, 3, 5)], vec![1, 6, 5]);
    let clusters = [stats(40, 1.0, 0), stats(1, 0.01, 0), stats(2, 0.02, 0)];
    let extras = [ClusterExtras::default(); 3];
    let s = grow(&graph, &clusters, &extras, None, &colour_only(), PAPER);
    assert_eq!(s.of_cluster, vec![1, 2, 3], "too unlike to merge by similarity");
    let s = grow(
        &graph,
        &clusters,
        &extras,
        None,
        &colour_only(),
        Thresholds { absorb: 5, ..PAPER },
    );
    assert_eq!(s.of_cluster, vec![1, 1, 1]);
    // At 3 points the pair is big enough to stand alone after the first pass.
    let s = grow(
        &graph,
        &clusters,
        &extras,
        None,
        &colour_only(),
        Thresholds { absorb: 3, ..PAPER },
    );
    assert_eq!(s.of_cluster, vec![1, 2, 2]);
}

/// `stats` with its centroid at height `z`.
fn stats_at(size: u32, z: f32, label: u16) -> ClusterStats {
    ClusterStats {
        centroid: [0.0, 0.0, z],
        ..stats(size, 0.5, label)
    }
}

#[test]
fn the_noisy_profile_merges_by_absorption_alone() {
    // 1 and 2 look alike (S = 2) and touch; 3 (4 points, alike too) touches 1
    // most but lies at 2's height.
    let graph = ClusterGraph::from_edges(
        3,
        vec![edge_of(1, 2, 9), edge_of(1, 3, 4), edge_of(2, 3, 1)],
        vec![13, 10, 5],
    );
    let clusters = [stats_at(40, 0.0, 0), stats_at(40, 1.0, 0), stats_at(4, 0.9, 0)];
    let extras = [ClusterExtras::default(); 3];
    let outdoor = MergeConfig::outdoor();
    let s = grow(
        &graph,
        &clusters,
        &extras,
        None,
        &outdoor.similarity,
        outdoor.thresholds,
    );
    assert_eq!(s.of_cluster, vec![1, 1, 1], "alike clusters merge outdoors");
    let noisy = MergeConfig::noisy();
    let s = grow(&graph, &clusters, &extras, None, &noisy.similarity, noisy.thresholds);
    assert_eq!(
        s.of_cluster,
        vec![1, 2, 2],
        "only the fragment under 28 points moves, to its own height"
    );
}

#[test]
fn absorbing_by_height_takes_the_smallest_steps_first() {
    // Ground 1 (z 0, 50 points) and a bush 2 (z 1.0, 50 points) beside it;
    // fragment 3 (z 0.1, 3 points) touches the bush on 6 edges and the ground
    // on 2; fragment 4 (z 0.15, 2 points) touches 3 and, once, the bush.
    let graph = ClusterGraph::from_edges(
        4,
        vec![
            edge_of(1, 2, 9),
            edge_of(1, 3, 2),
            edge_of(2, 3, 6),
            edge_of(2, 4, 1),
            edge_of(3, 4, 3),
        ],
        vec![11, 16, 11, 4],
    );
    let clusters = [
        stats_at(50, 0.0, 0),
        stats_at(50, 1.0, 0),
        stats_at(3, 0.1, 0),
        stats_at(2, 0.15, 0),
    ];
    let extras = [ClusterExtras::default(); 4];
    // No merging by similarity, as in the noisy profile: only absorption moves.
    let by = |absorb_by| Thresholds {
        absorb: 10,
        absorb_by,
        ..MergeConfig::noisy().thresholds
    };
    let height = by(AbsorbRule::Height { normal_weight: 0.1 });
    // The edge count sends both fragments into the bush.
    let s = grow(&graph, &clusters, &extras, None, &colour_only(), by(AbsorbRule::Edges));
    assert_eq!(s.of_cluster, vec![1, 2, 2, 2]);
    // By height, 3 and 4 join first (step 0.05), the pair (5 points) is still
    // under 10 and joins the ground (0.1) before the bush (0.85, 0.9); the
    // ground and the bush are both large enough and stay apart.
    let s = grow(&graph, &clusters, &extras, None, &colour_only(), height);
    assert_eq!(s.of_cluster, vec![1, 2, 1, 1]);
    // The normals count too: at 0.1 m per unit of 1 − |cos|, a boundary where
    // the normals disagree (cos 0) costs 0.1 m more, so a ground edge at step
    // 0.1 that crosses a crease loses to a bush edge at step 0.15.
    let creased = ClusterGraph::from_edges(
        3,
        vec![
            ClusterEdge {
                mean_cos: 0.0,
                ..edge_of(1, 3, 1)
            },
            edge_of(2, 3, 1),
        ],
        vec![1, 1, 2],
    );
    let clusters = [stats_at(50, 0.0, 0), stats_at(50, 0.25, 0), stats_at(3, 0.1, 0)];
    let s = grow(&creased, &clusters, &extras[..3], None, &colour_only(), height);
    assert_eq!(s.of_cluster, vec![1, 2, 2]);
    // A clicked fragment never joins a segment of another class: it takes the
    // next smallest step instead.
    let clusters = [
        stats_at(50, 0.0, 9),
        stats_at(50, 1.0, 0),
        stats_at(3, 0.1, 11),
        stats_at(2, 0.15, 0),
    ];
    let s = grow(&graph, &clusters, &extras, None, &colour_only(), height);
    assert_eq!(s.of_cluster, vec![1, 2, 2, 2]);
    assert_eq!(s.labels, vec![9, 11]);
}

#[test]
fn the_stage_fills_segments_pseudo_labels_and_instances() {
    // Two boxes of points far apart, each one cluster of expansion; a car click on one.
    let classes = ClassTable::default();
    let car = classes.id("car").unwrap();
    let a = plane([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], (5, 5), 0.1);
    let b = plane([9.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], (5, 5), 0.1);
    let (cloud, normals, cluster, knn) = scene(&[(a, [0.0, 0.0, 1.0]), (b, [0.0, 0.0, 1.0])], 8);
    let mut frame = Frame::new(0, 0, "velo_link", cloud);
    frame.annotations.knn = Some(knn);
    frame.annotations.normals = Some(normals);
    frame.annotations.cluster = Some(cluster);
    frame.annotations.clusters = vec![stats(25, 0.5, car), stats(25, 0.5, 0)];
    frame.annotations.pseudo_labels = Some([vec![car; 25], vec![0; 25]].concat());
    lidarflow::merge::annotate(&mut frame, &MergeConfig::outdoor(), &classes).unwrap();
    let a = &frame.annotations;
    assert_eq!(a.segment.as_deref().unwrap(), [vec![1; 25], vec![2; 25]].concat());
    assert_eq!(a.segments.len(), 2);
    assert_eq!(a.segments[0].size, 25);
    assert_eq!(a.segments[0].label, car);
    assert_eq!(
        a.pseudo_labels.as_deref().unwrap(),
        [vec![car; 25], vec![0; 25]].concat()
    );
    assert_eq!(
        a.instance.as_deref().unwrap(),
        [vec![1; 25], vec![0; 25]].concat(),
        "car is a thing class"
    );
    // Without expansion first, a clear error.
    let mut bare = Frame::new(0, 0, "velo_link", PointCloud::default());
    let e = lidarflow::merge::annotate(&mut bare, &MergeConfig::outdoor(), &classes).unwrap_err();
    assert!(e.to_string().contains("`expand`"), "{e}");
}
