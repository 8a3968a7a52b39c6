//! The filters against hand-computed cases (PCL's PassThrough / CropBox,
//! VoxelGrid and Statistical / RadiusOutlierRemoval as the reference), and
//! through a pipeline: every input point is still written.

mod common;

use lidarflow::filter::crop::{crop, Aabb, CropConfig};
use lidarflow::filter::outlier::{inliers, OutlierConfig};
use lidarflow::filter::voxel::{downsample, VoxelConfig};
use lidarflow::{Frame, PointCloud};

fn frame_of(points: &[[f32; 4]]) -> Frame {
    let mut cloud = PointCloud::with_capacity(points.len());
    for p in points {
        cloud.push(p[0], p[1], p[2], p[3]);
    }
    Frame::new(0, 0, "velo", cloud)
}

fn xs(frame: &Frame) -> Vec<f32> {
    frame.points.x.clone()
}

#[test]
fn a_crop_box_keeps_its_inside_bounds_included_or_with_negative_its_outside() {
    let points = [
        [0.0, 0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0, 0.0],  // on the boundary: kept, as PCL
        [1.01, 0.0, 0.0, 0.0], // just outside
        [0.5, -1.0, 0.5, 0.0],
        [0.5, 0.0, 2.5, 0.0], // above
    ];
    let inside = Aabb::from_bounds([-1.0, 1.0, -1.0, 1.0, -1.0, 1.0]);
    let mut f = frame_of(&points);
    let removed = crop(
        &mut f,
        &CropConfig {
            inside: Some(inside),
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(removed, 2);
    assert_eq!(xs(&f), [0.0, 1.0, 0.5]);
    let mut f = frame_of(&points);
    crop(
        &mut f,
        &CropConfig {
            inside: Some(inside),
            negative: true,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(xs(&f), [1.01, 0.5]);
}

#[test]
fn range_field_of_view_and_ego_limits_as_computed_by_hand() {
    // Distances 1, 5, 10, 50 along the axes and diagonals.
    let points = [
        [1.0, 0.0, 0.0, 0.0],   // r 1, az 0
        [0.0, 5.0, 0.0, 0.0],   // r 5, az 90
        [-10.0, 0.0, 0.0, 0.0], // r 10, az 180
        [3.0, -4.0, 0.0, 0.0],  // r 5, az -53.13
        [30.0, 0.0, 40.0, 0.0], // r 50, az 0, elevation 53.13
    ];
    let run = |config: CropConfig| {
        let mut f = frame_of(&points);
        crop(&mut f, &config).unwrap();
        xs(&f)
    };
    let range = |lo, hi| CropConfig {
        range: Some([lo, hi]),
        ..Default::default()
    };
    assert_eq!(run(range(2.0, 10.0)), [0.0, -10.0, 3.0]);
    assert_eq!(run(range(5.0, 5.0)), [0.0, 3.0], "bounds inclusive");
    let azimuth = |from, to| CropConfig {
        azimuth: Some([from, to]),
        ..Default::default()
    };
    assert_eq!(run(azimuth(-60.0, 45.0)), [1.0, 3.0, 30.0], "the front");
    assert_eq!(run(azimuth(135.0, -135.0)), [-10.0], "the back, across ±180°");
    assert_eq!(run(azimuth(-50.0, 45.0)), [1.0, 30.0]);
    let elevation = CropConfig {
        elevation: Some([-10.0, 45.0]),
        ..Default::default()
    };
    assert_eq!(run(elevation), [1.0, 0.0, -10.0, 3.0]);
    // The ego box around the sensor takes the nearest return.
    let ego = CropConfig {
        ego: Some(Aabb::from_bounds([-2.0, 2.0, -1.0, 1.0, -1.0, 1.0])),
        ..Default::default()
    };
    assert_eq!(run(ego), [0.0, -10.0, 3.0, 30.0]);
    // Measured from a sensor at (0, 5, 0): the second point is at distance 0.
    let from_sensor = CropConfig {
        range: Some([0.5, 100.0]),
        sensor: Some([0.0, 5.0, 0.0]),
        ..Default::default()
    };
    assert_eq!(run(from_sensor), [1.0, -10.0, 3.0, 30.0]);
}

#[test]
fn a_voxel_grid_gives_each_voxel_its_centroid_and_every_input_point_its_voxels_label() {
    let points = [
        [0.1, 0.1, 0.1, 1.0],
        [0.3, 0.2, 0.4, 3.0],   // same 0.5 m voxel as the first
        [0.6, 0.1, 0.1, 5.0],   // next voxel in x
        [-0.1, 0.1, 0.1, 7.0],  // negative side: voxel -1 (floor)
        [0.45, 0.05, 0.3, 2.0], // first voxel again
    ];
    let mut f = frame_of(&points);
    let voxels = downsample(
        &mut f,
        &VoxelConfig {
            size: 0.5,
            min_points: 1,
        },
    )
    .unwrap();
    assert_eq!(voxels, 3);
    let near = |a: f32, b: f32| (a - b).abs() < 1e-6;
    assert!(near(f.points.x[0], (0.1 + 0.3 + 0.45) / 3.0) && near(f.points.z[0], (0.1 + 0.4 + 0.3) / 3.0));
    assert!(near(f.points.intensity[0], 2.0));
    assert_eq!((f.points.x[1], f.points.x[2]), (0.6, -0.1));
    // Labels per voxel reach all five input points; their own positions are kept.
    assert_eq!(*f.layout.scatter(&[10u16, 20, 30], 0), [10, 10, 20, 30, 10]);
    assert_eq!(*f.layout.input_columns(&f.points)[0], [0.1, 0.3, 0.6, -0.1, 0.45]);
    // min_points 2: the single-point voxels go, and their points are written with 0.
    let mut f = frame_of(&points);
    let voxels = downsample(
        &mut f,
        &VoxelConfig {
            size: 0.5,
            min_points: 2,
        },
    )
    .unwrap();
    assert_eq!(voxels, 1);
    assert_eq!(*f.layout.scatter(&[10u16], 0), [10, 10, 0, 0, 10]);
}

/// A 5 × 5 grid at 1 m spacing and one point 10 m away.
fn grid_and_a_stray() -> Frame {
    let mut points: Vec<[f32; 4]> = (0..25).map(|i| [(i % 5) as f32, (i / 5) as f32, 0.0, 0.0]).collect();
    points.push([12.0, 2.0, 0.0, 0.0]);
    frame_of(&points)
}

#[test]
fn radius_outlier_removal_counts_the_other_points_within_the_radius() {
    let f = grid_and_a_stray();
    // Within 1.0 m: corners have 2 others, edges 3, inner points 4, the stray 0.
    let keep = inliers(
        &f,
        &OutlierConfig::Radius {
            radius: 1.0,
            min_neighbors: 3,
        },
    );
    let removed: Vec<usize> = (0..keep.len()).filter(|&i| !keep[i]).collect();
    assert_eq!(removed, [0, 4, 20, 24, 25], "the four corners and the stray");
    let keep = inliers(
        &f,
        &OutlierConfig::Radius {
            radius: 1.0,
            min_neighbors: 1,
        },
    );
    assert_eq!(keep.iter().filter(|&&k| !k).count(), 1);
    assert!(!keep[25]);
}

#[test]
fn statistical_outlier_removal_matches_the_hand_computed_threshold() {
    // Points on a line at 0, 1, 2, 3 and one at 10; k = 1.
    // Mean distances to the nearest other point: 1, 1, 1, 1, 7.
    // Mean 2.2; sample σ = sqrt((4·1.44 + 23.04) / 4) = 2.683; 2.2 + 1·σ = 4.883.
    let f = frame_of(&[
        [0.0, 0.0, 0.0, 0.0],
        [1.0, 0.0, 0.0, 0.0],
        [2.0, 0.0, 0.0, 0.0],
        [3.0, 0.0, 0.0, 0.0],
        [10.0, 0.0, 0.0, 0.0],
    ]);
    let keep = inliers(&f, &OutlierConfig::Statistical { k: 1, std_mul: 1.0 });
    assert_eq!(keep, [true, true, true, true, false]);
    // At std_mul 2: threshold 7.566 > 7, everything stays.
    let keep = inliers(&f, &OutlierConfig::Statistical { k: 1, std_mul: 2.0 });
    assert!(keep.iter().all(|&k| k));
}

#[test]
fn filters_in_a_pipeline_write_every_input_point() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out.mcap");
    let text = format!(
        "[[node]]\nid = \"source\"\nop = \"sim-source\"\nframes = 2\n\n\
         [[node]]\nid = \"crop\"\nop = \"crop\"\ninputs = [\"source\"]\nrange = [2, 60]\nego = [-2.5, 2.5, -1.2, 1.2, -3, 1]\n\n\
         [[node]]\nid = \"voxel\"\nop = \"voxel\"\ninputs = [\"crop\"]\nsize = 0.2\n\n\
         [[node]]\nid = \"outlier\"\nop = \"outlier\"\ninputs = [\"voxel\"]\nmethod = \"radius\"\nradius = 1.0\nmin_neighbors = 2\n\n\
         [[node]]\nid = \"geometry\"\nop = \"geometry\"\ninputs = [\"outlier\"]\n\n\
         [[node]]\nid = \"expand\"\nop = \"expand\"\ninputs = [\"geometry\"]\n\n\
         [[node]]\nid = \"sink\"\nop = \"mcap-sink\"\ninputs = [\"expand\"]\npath = \"{}\"\n",
        out.display()
    );
    let report = common::run_text(&text, "filters.toml");
    assert_eq!(report.node("sink").unwrap().frames_out, 2);
    // The labelled clouds hold exactly the simulator's points, in order.
    let classes = std::sync::Arc::new(lidarflow::ClassTable::default());
    let sim = lidarflow::sim::Simulator::new(
        lidarflow::sim::SimConfig {
            frames: 2,
            ..Default::default()
        },
        &classes,
    );
    let bytes = std::fs::read(&out).unwrap();
    let mut clouds = 0;
    for message in mcap::MessageStream::new(&bytes).unwrap() {
        let message = message.unwrap();
        if message.channel.topic != "/lidarflow/labels" {
            continue;
        }
        let schema = message.channel.schema.as_ref().unwrap();
        let format =
            lidarflow::io::cloud::CloudFormat::detect(&schema.name, &message.channel.message_encoding).unwrap();
        let decoded = format.decode_with(&message.data, &[], Default::default()).unwrap();
        let input = sim.frame(clouds);
        assert_eq!(
            decoded.cloud.points.len(),
            input.len(),
            "frame {clouds}: every input point written"
        );
        assert_eq!(decoded.cloud.points.x, input.points.x);
        clouds += 1;
    }
    assert_eq!(clouds, 2);
}
