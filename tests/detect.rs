//! Boxes: rotated IoU, AP and NMS against hand-computed figures; box fitting
//! on sampled box surfaces (all sides, one side, with strays); a segment of
//! two touching objects split into two instances.

use std::f32::consts::{FRAC_PI_2, FRAC_PI_4};

use lidarflow::detect::instances::{instances_of, InstanceConfig};
use lidarflow::detect::{bev_iou, fit_box, iou_3d, nms, typical_size, FitMode};
use lidarflow::eval::boxes::{average_precision, recall, recall_by_points, BoxFrame, Overlap};
use lidarflow::frame::Box3;

fn boxed(center: [f32; 3], size: [f32; 3], yaw: f32) -> Box3 {
    Box3 {
        center,
        size,
        yaw,
        class: 1,
        score: 1.0,
        instance: 0,
    }
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-5
}

#[test]
fn rotated_iou_equals_hand_computed_overlaps() {
    let a = boxed([0.0, 0.0, 0.5], [2.0, 2.0, 1.0], 0.0);
    assert!(close(bev_iou(&a, &a), 1.0) && close(iou_3d(&a, &a), 1.0), "identical");
    // Shifted by 1 m: 2 m² shared of 6.
    let shifted = boxed([1.0, 0.0, 0.5], [2.0, 2.0, 1.0], 0.0);
    assert!(close(bev_iou(&a, &shifted), 1.0 / 3.0) && close(iou_3d(&a, &shifted), 1.0 / 3.0));
    // A 4 × 2 box and itself turned 90°: a 2 × 2 square shared of 12.
    let long = boxed([0.0, 0.0, 0.5], [4.0, 2.0, 1.0], 0.0);
    let turned = boxed([0.0, 0.0, 0.5], [4.0, 2.0, 1.0], FRAC_PI_2);
    assert!(close(bev_iou(&long, &turned), 1.0 / 3.0));
    // A 2 × 2 square and itself turned 45°: the shared regular octagon is 8(√2 − 1).
    let octagon = 8.0 * (2f64.sqrt() - 1.0);
    let diamond = boxed([0.0, 0.0, 0.5], [2.0, 2.0, 1.0], FRAC_PI_4);
    assert!(close(bev_iou(&a, &diamond), octagon / (8.0 - octagon)));
    // Disjoint.
    let far = boxed([5.0, 0.0, 0.5], [2.0, 2.0, 1.0], 0.3);
    assert_eq!((bev_iou(&a, &far), iou_3d(&a, &far)), (0.0, 0.0));
    // One inside another: 1 × 1 × 1 in 2 × 2 × 2.
    let big = boxed([0.0, 0.0, 0.0], [2.0, 2.0, 2.0], 0.0);
    let small = boxed([0.1, -0.1, 0.1], [1.0, 1.0, 1.0], 0.7);
    assert!(close(bev_iou(&big, &small), 0.25) && close(iou_3d(&big, &small), 0.125));
    // Same footprint, heights [0, 2] and [1, 3]: one third in 3D, all of it in bird's-eye view.
    let low = boxed([0.0, 0.0, 1.0], [2.0, 2.0, 2.0], 0.0);
    let high = boxed([0.0, 0.0, 2.0], [2.0, 2.0, 2.0], 0.0);
    assert!(close(bev_iou(&low, &high), 1.0) && close(iou_3d(&low, &high), 1.0 / 3.0));
}

#[test]
fn average_precision_of_a_hand_made_list_equals_the_hand_computed_figure() {
    let truth = vec![
        boxed([0.0, 0.0, 0.5], [4.0, 2.0, 1.5], 0.0),
        boxed([10.0, 0.0, 0.5], [4.0, 2.0, 1.5], 0.0),
        boxed([20.0, 0.0, 0.5], [4.0, 2.0, 1.5], 0.0),
    ];
    let scored = |b: Box3, score: f32| Box3 { score, ..b };
    let frame = BoxFrame {
        predicted: vec![
            scored(truth[0], 0.9),                                      // hit
            scored(boxed([30.0, 0.0, 0.5], [4.0, 2.0, 1.5], 0.0), 0.8), // miss
            scored(truth[1], 0.7),                                      // hit
        ],
        truth: truth.clone(),
        truth_points: vec![100; 3],
        ignore: Vec::new(),
    };
    // Precision 1 up to recall 1/3 (13 of the 40 points), 2/3 up to 2/3 (13 more), 0 beyond.
    let want = (13.0 * 1.0 + 13.0 * 2.0 / 3.0) / 40.0;
    let ap = average_precision(std::slice::from_ref(&frame), 1, Overlap::Bev, 0.7).unwrap();
    assert!(close(ap, want), "{ap} vs {want}");
    assert!(close(
        recall(std::slice::from_ref(&frame), 1, Overlap::Bev, 0.5).unwrap(),
        2.0 / 3.0
    ));
    // By points inside the truth box: the two found have 12 and 150, the missed one 7.
    let banded = BoxFrame {
        truth_points: vec![12, 150, 7],
        ..frame.clone()
    };
    let bands: Vec<(usize, usize, usize)> = recall_by_points(&[banded], 1, Overlap::Bev, 0.5)
        .iter()
        .map(|b| (b.min_points, b.truth, b.found))
        .collect();
    assert_eq!(bands, vec![(5, 1, 0), (10, 1, 1), (30, 0, 0), (100, 1, 1)]);
    // The missed box in an ignore region, the unfound truth box with 4 points: neither
    // counts, so every counted truth box is found and nothing is wrong.
    let lenient = BoxFrame {
        ignore: vec![boxed([30.0, 0.0, 0.5], [6.0, 6.0, 3.0], 0.0)],
        truth_points: vec![100, 100, 4],
        ..frame
    };
    assert!(close(
        average_precision(&[lenient], 1, Overlap::ThreeD, 0.7).unwrap(),
        1.0
    ));
    assert_eq!(average_precision(&[], 1, Overlap::Bev, 0.5), None, "no truth, no AP");
}

#[test]
fn nms_keeps_the_best_of_each_overlapping_group_per_class() {
    let b = |x: f32, score: f32, class: u16| Box3 {
        score,
        class,
        ..boxed([x, 0.0, 0.5], [4.0, 2.0, 1.5], 0.0)
    };
    let kept = nms(&[b(0.0, 0.6, 1), b(0.5, 0.9, 1), b(0.2, 0.8, 6), b(10.0, 0.3, 1)], 0.1);
    let got: Vec<(f32, u16)> = kept.iter().map(|k| (k.center[0], k.class)).collect();
    assert_eq!(got, vec![(0.5, 1), (0.2, 6), (10.0, 1)]);

    // The first list outranks the second whatever the scores: the 0.9 box of
    // the second loses to the 0.6 box it overlaps, its 0.95 box elsewhere and
    // its box of another class stay, and the survivors come by falling score.
    let kept = lidarflow::detect::nms_first_then(
        &[b(0.0, 0.6, 1)],
        &[b(0.5, 0.9, 1), b(20.0, 0.95, 1), b(0.2, 0.8, 6)],
        0.1,
    );
    let got: Vec<(f32, u16)> = kept.iter().map(|k| (k.center[0], k.class)).collect();
    assert_eq!(got, vec![(20.0, 1), (0.2, 6), (0.0, 1)]);
}

/// Points on the side faces and roof of `b`, spaced `step` metres, keeping
/// the faces whose outward normal points to the sensor at the origin when
/// `visible_only`; every 100th point moved 3 m off as a stray.
fn sample_surface(b: &Box3, step: f32, visible_only: bool) -> Vec<[f32; 3]> {
    let (c, s) = (b.yaw.cos(), b.yaw.sin());
    let to_world = |u: f32, v: f32, w: f32| {
        [
            b.center[0] + c * u - s * v,
            b.center[1] + s * u + c * v,
            b.center[2] + w,
        ]
    };
    let (hl, hw, hh) = (b.size[0] / 2.0, b.size[1] / 2.0, b.size[2] / 2.0);
    let mut out = Vec::new();
    // (fixed axis, value, outward normal in box frame)
    for (axis, value) in [(0, hl), (0, -hl), (1, hw), (1, -hw)] {
        let normal = if axis == 0 {
            [value.signum(), 0.0]
        } else {
            [0.0, value.signum()]
        };
        let n_world = [c * normal[0] - s * normal[1], s * normal[0] + c * normal[1]];
        let face = to_world(
            if axis == 0 { value } else { 0.0 },
            if axis == 1 { value } else { 0.0 },
            0.0,
        );
        if visible_only && n_world[0] * face[0] + n_world[1] * face[1] >= 0.0 {
            continue;
        }
        let span = if axis == 0 { hw } else { hl };
        let mut t = -span;
        while t <= span {
            let mut h = -hh;
            while h <= hh {
                let (u, v) = if axis == 0 { (value, t) } else { (t, value) };
                out.push(to_world(u, v, h));
                h += step;
            }
            t += step;
        }
    }
    for (i, p) in out.iter_mut().enumerate() {
        if i % 100 == 50 {
            p[0] += 3.0;
        }
    }
    out
}

fn yaw_error(a: f32, b: f32) -> f32 {
    let d = (a - b).rem_euclid(std::f32::consts::PI);
    d.min(std::f32::consts::PI - d)
}

#[test]
fn box_fitting_recovers_centre_size_and_yaw_from_full_and_one_sided_views() {
    let car = boxed([12.0, 4.0, 0.8], [4.2, 1.8, 1.55], 0.5);
    let typical = typical_size("car");
    for visible_only in [false, true] {
        let points = sample_surface(&car, 0.1, visible_only);
        let fitted = fit_box(&points, FitMode::Oriented, typical, None).unwrap();
        let what = if visible_only { "one-sided" } else { "full" };
        let offset = ((fitted.center[0] - car.center[0]).powi(2) + (fitted.center[1] - car.center[1]).powi(2)).sqrt();
        assert!(offset < 0.2, "{what}: centre off by {offset} m: {fitted:?}");
        assert!((fitted.center[2] - car.center[2]).abs() < 0.1, "{what}: {fitted:?}");
        for a in 0..3 {
            assert!(
                (fitted.size[a] - car.size[a]).abs() < 0.2,
                "{what}: size {a}: {fitted:?}"
            );
        }
        let dyaw = yaw_error(fitted.yaw, car.yaw).to_degrees();
        assert!(dyaw < 2.0, "{what}: yaw off by {dyaw}°");
        assert!(bev_iou(&fitted, &car) > 0.8, "{what}: IoU {}", bev_iou(&fitted, &car));
    }
    // Only the rear face seen (a car straight ahead): the typical length grows away from the sensor.
    let ahead = boxed([15.0, 0.0, 0.8], [4.2, 1.8, 1.55], 0.0);
    let rear: Vec<[f32; 3]> = sample_surface(&ahead, 0.1, true)
        .into_iter()
        .filter(|p| p[0] < 13.0)
        .collect();
    let fitted = fit_box(&rear, FitMode::Oriented, typical, None).unwrap();
    assert!(yaw_error(fitted.yaw, 0.0).to_degrees() < 2.0, "{fitted:?}");
    assert!(
        (fitted.center[0] - 15.0).abs() < 0.2 && (fitted.size[0] - 4.2).abs() < 0.05,
        "{fitted:?}"
    );
    // A far car ahead seen from behind and above: its rear face and 1.3 m of the
    // roof, a patch wider (1.8 m) than it is deep. The hidden length lies along
    // the line of sight, though the longer visible side runs across it.
    let far = boxed([40.0, 2.0, 0.8], [4.2, 1.8, 1.55], 0.05);
    let (c, s) = (far.yaw.cos(), far.yaw.sin());
    let mut patch = Vec::new();
    for i in 0..=18 {
        let v = -0.9 + 0.1 * i as f32;
        for k in 0..=15 {
            patch.push((-2.1, v, -0.775 + 0.1 * k as f32));
        }
        for k in 0..=13 {
            patch.push((-2.1 + 0.1 * k as f32, v, 0.775));
        }
    }
    let patch: Vec<[f32; 3]> = patch
        .into_iter()
        .map(|(u, v, w)| {
            [
                far.center[0] + c * u - s * v,
                far.center[1] + s * u + c * v,
                far.center[2] + w,
            ]
        })
        .collect();
    let fitted = fit_box(&patch, FitMode::Oriented, typical, None).unwrap();
    assert!(yaw_error(fitted.yaw, far.yaw).to_degrees() < 3.0, "{fitted:?}");
    assert!(
        (fitted.size[0] - 4.2).abs() < 0.05 && bev_iou(&fitted, &far) > 0.8,
        "{fitted:?}"
    );
    // The gap under a car: no points below 0.3 m, the ground at 0 known; the box reaches it.
    let raised: Vec<[f32; 3]> = sample_surface(&car, 0.1, true)
        .into_iter()
        .filter(|p| p[2] > 0.3)
        .collect();
    let fitted = fit_box(&raised, FitMode::Oriented, typical, Some(0.02)).unwrap();
    assert!(
        (fitted.center[2] - 0.8).abs() < 0.05 && (fitted.size[2] - 1.55).abs() < 0.1,
        "{fitted:?}"
    );
    // Only the body below 0.5 m over the car's bottom (the cabin and roof in
    // another segment), the ground at the bottom: the box keeps its bottom and
    // takes the typical height; without typical sizes it stays the points' extent.
    let bottom = car.center[2] - car.size[2] / 2.0;
    let body: Vec<[f32; 3]> = sample_surface(&car, 0.1, true)
        .into_iter()
        .filter(|p| p[2] < bottom + 0.5)
        .collect();
    let fitted = fit_box(&body, FitMode::Oriented, typical, Some(bottom)).unwrap();
    assert!(
        (fitted.center[2] - car.center[2]).abs() < 0.05 && (fitted.size[2] - 1.55).abs() < 1e-4,
        "{fitted:?}"
    );
    let fitted = fit_box(&body, FitMode::Oriented, None, Some(bottom)).unwrap();
    assert!(fitted.size[2] < 0.55, "{fitted:?}");
    // Axis-aligned (indoor): yaw 0, the points' extent.
    let table = boxed([2.0, 1.0, 0.4], [1.2, 0.8, 0.8], 0.0);
    let fitted = fit_box(&sample_surface(&table, 0.05, false), FitMode::AxisAligned, None, None).unwrap();
    assert_eq!(fitted.yaw, 0.0);
    assert!(
        (fitted.size[0] - 1.2).abs() < 0.1 && (fitted.size[1] - 0.8).abs() < 0.1,
        "{fitted:?}"
    );
}

/// A car's typical size, whatever the class (the instance tests' one thing class).
fn car_size(_: u16) -> Option<[f32; 3]> {
    Some([4.2, 1.8, 1.55])
}

#[test]
fn a_segment_of_two_parked_cars_is_split_where_its_footprint_has_a_gap() {
    let first = boxed([10.0, 5.0, 0.8], [4.2, 1.8, 1.55], 0.0);
    let second = boxed([14.8, 5.0, 0.8], [4.2, 1.8, 1.55], 0.0); // 0.6 m behind the first
                                                                 // The surfaces with the strays that fall inside the boxes (inside a car's
                                                                 // footprint, away from its faces: a piece of their own, which joins its car).
    let on = |b: &Box3| {
        let grown = Box3 {
            size: b.size.map(|s| s + 0.05),
            ..*b
        };
        sample_surface(b, 0.1, false)
            .into_iter()
            .filter(move |p| lidarflow::detect::iou::contains(&grown, *p))
    };
    let mut points: Vec<[f32; 3]> = on(&first).collect();
    let n_first = points.len();
    points.extend(on(&second));
    let n = points.len();
    let (x, y): (Vec<f32>, Vec<f32>) = points.iter().map(|p| (p[0], p[1])).unzip();
    let semantic = vec![1u16; n];
    let segment = vec![7u32; n]; // one segment holds both
    let objects_of = |is_thing: fn(u16) -> bool, config: InstanceConfig| {
        instances_of(&x, &y, &semantic, &segment, is_thing, car_size, config)
    };
    let (instance, objects) = objects_of(|c| c == 1, InstanceConfig::default());
    let sizes: Vec<usize> = objects.iter().map(|o| o.points.len()).collect();
    assert_eq!(
        objects.len(),
        2,
        "split in two: {sizes:?} of {n_first} + {}",
        n - n_first
    );
    assert!(instance[..n_first].iter().all(|&i| i == instance[0]));
    assert!(instance[n_first..].iter().all(|&i| i == instance[n_first]));
    assert_ne!(instance[0], instance[n_first]);
    assert!(objects.iter().all(|o| o.class == 1 && o.score == 1.0));
    // Touching (no gap), they stay one object; a stuff class makes none.
    let (_, joined) = objects_of(
        |c| c == 1,
        InstanceConfig {
            cell: 1.0,
            min_points: 10,
        },
    );
    assert_eq!(joined.len(), 1);
    let (none, stuff) = objects_of(|_| false, InstanceConfig::default());
    assert!(stuff.is_empty() && none.iter().all(|&i| i == 0));
}

#[test]
fn a_car_whose_roof_is_striped_by_far_apart_scan_lines_stays_one_object() {
    // Near the sensor the roof is seen at a grazing angle: a few scan lines
    // across it, 0.95 m apart, with bare footprint between them (wider than the
    // 0.3 m cells' reach, 0.85 m diagonally).
    let car = boxed([8.0, 3.0, 0.8], [4.4, 1.8, 1.55], 0.3);
    let (sin, cos) = car.yaw.sin_cos();
    let mut points = Vec::new();
    for stripe in 0..5 {
        let u = -1.9 + 0.95 * stripe as f32;
        for k in 0..18 {
            let v = -0.85 + 0.1 * k as f32;
            points.push((car.center[0] + cos * u - sin * v, car.center[1] + sin * u + cos * v));
        }
    }
    let (x, y): (Vec<f32>, Vec<f32>) = points.into_iter().unzip();
    let n = x.len();
    let (semantic, segment) = (vec![1u16; n], vec![3u32; n]);
    let objects_of = |typical: fn(u16) -> Option<[f32; 3]>| {
        instances_of(
            &x,
            &y,
            &semantic,
            &segment,
            |c| c == 1,
            typical,
            InstanceConfig::default(),
        )
    };
    let (instance, objects) = objects_of(car_size);
    assert_eq!(objects.len(), 1);
    assert_eq!(objects[0].points.len(), n);
    assert!(instance.iter().all(|&i| i == objects[0].id));
    // Without the class's size, the gaps would cut the car into its stripes.
    let (_, stripes) = objects_of(|_| None);
    assert_eq!(stripes.len(), 5);
}

/// A frame of one car (its sampled surface, one segment, called car with
/// score 0.8) and the given votes on every point.
fn car_frame(car: &Box3, vote: lidarflow::frame::ObjectVote) -> lidarflow::Frame {
    let mut points = lidarflow::PointCloud::with_capacity(1000);
    for p in sample_surface(car, 0.1, false) {
        points.push(p[0], p[1], p[2], 0.5);
    }
    let n = points.len();
    let mut frame = lidarflow::Frame::new(0, 0, "velo_link", points);
    let a = &mut frame.annotations;
    a.semantic = Some(vec![1; n]);
    a.semantic_score = Some(vec![0.8; n]);
    a.segment = Some(vec![1; n]);
    a.object_votes = Some(vec![vote; n]);
    frame
}

#[test]
fn detect_takes_fitted_learned_or_both_boxes_and_thins_both_by_nms() {
    use lidarflow::detect::{annotate, BoxSource, DetectConfig};
    use lidarflow::frame::ObjectVote;
    let car = boxed([10.0, 5.0, 0.8], [4.2, 1.8, 1.55], 0.3);
    let classes = lidarflow::ClassTable::default();
    let run = |vote: ObjectVote, source: BoxSource| {
        let mut frame = car_frame(&car, vote);
        // The votes' own boxes: refitted, a box voted elsewhere would move onto the car.
        let config = DetectConfig {
            source,
            refit: false,
            ..DetectConfig::default()
        };
        annotate(&mut frame, &config, &classes).unwrap();
        frame.annotations.boxes
    };
    // The head votes, sure (0.95), for the car's own box; and elsewhere, unsure (0.6).
    let on_car = ObjectVote {
        objectness: 0.95,
        center: car.center,
        size: car.size,
        yaw: car.yaw,
    };
    let away = ObjectVote {
        objectness: 0.6,
        center: [30.0, -4.0, 0.8],
        ..on_car
    };
    let fitted = run(on_car, BoxSource::Fitted);
    assert_eq!(fitted.len(), 1);
    // Its points' class score, times its support n / (n + 30).
    let n = sample_surface(&car, 0.1, false).len() as f32;
    let fitted_score = 0.8 * n / (n + lidarflow::detect::SUPPORT);
    assert!(
        (fitted[0].score - fitted_score).abs() < 1e-4,
        "a fitted box scores its points' class score times its support ({fitted_score}): {fitted:?}"
    );
    let learned = run(on_car, BoxSource::Learned);
    assert_eq!(learned.len(), 1);
    // Its voters' objectness, times their support: every point voted.
    let learned_score = 0.95 * n / (n + lidarflow::detect::SUPPORT);
    assert!(
        (learned[0].score - learned_score).abs() < 1e-4 && bev_iou(&learned[0], &car) > 0.999,
        "{learned:?}"
    );
    // Both, on one object: the fitted box outranks the surer learned one.
    let both = run(on_car, BoxSource::Both);
    assert_eq!(both, fitted);
    // Both, on two places: the two boxes, best first.
    let both = run(away, BoxSource::Both);
    assert_eq!(both.len(), 2, "{both:?}");
    assert!((both[0].score - fitted_score).abs() < 1e-4 && (both[1].center[0] - 30.0).abs() < 1e-4);
    let surer_elsewhere = run(
        ObjectVote {
            objectness: 0.95,
            ..away
        },
        BoxSource::Both,
    );
    assert!(
        (surer_elsewhere[0].center[0] - 30.0).abs() < 1e-3,
        "by falling score: {surer_elsewhere:?}"
    );
    // Votes below the objectness threshold make no learned box.
    let unsure = ObjectVote {
        objectness: 0.4,
        ..on_car
    };
    assert!(run(unsure, BoxSource::Learned).is_empty());
}

#[test]
fn a_learned_box_refitted_to_its_voters_sits_on_their_points_and_ignores_far_strays() {
    use lidarflow::detect::{annotate, BoxSource, DetectConfig};
    use lidarflow::frame::ObjectVote;
    let car = boxed([10.0, 5.0, 0.8], [4.2, 1.8, 1.55], 0.3);
    // Loose votes, as the head gives: 0.5 m off, too small, turned by 0.3 rad.
    let loose = ObjectVote {
        objectness: 0.9,
        center: [10.4, 5.3, 0.6],
        size: [3.5, 1.5, 1.0],
        yaw: 0.6,
    };
    let mut frame = car_frame(&car, loose);
    // 60 points (3 %, beyond the fitter's 2 % trim) 8 m away, called car, whose votes
    // strayed into the car's group.
    let n_car = frame.points.len();
    for k in 0..60 {
        frame.points.push(18.0 + 0.01 * k as f32, 5.0, 0.5, 0.5);
    }
    let extra = frame.points.len() - n_car;
    let a = &mut frame.annotations;
    a.semantic.as_mut().unwrap().extend(std::iter::repeat_n(1, extra));
    a.semantic_score
        .as_mut()
        .unwrap()
        .extend(std::iter::repeat_n(0.8, extra));
    a.segment.as_mut().unwrap().extend(std::iter::repeat_n(2, extra));
    a.object_votes
        .as_mut()
        .unwrap()
        .extend(std::iter::repeat_n(loose, extra));
    let classes = lidarflow::ClassTable::default();
    let learned = |refit: bool| {
        let mut frame = frame.clone();
        let config = DetectConfig {
            source: BoxSource::Learned,
            refit,
            ..DetectConfig::default()
        };
        annotate(&mut frame, &config, &classes).unwrap();
        assert_eq!(frame.annotations.boxes.len(), 1, "{:?}", frame.annotations.boxes);
        frame.annotations.boxes[0]
    };
    let voted = learned(false);
    assert!(bev_iou(&voted, &car) < 0.6, "the votes' box is loose: {voted:?}");
    let refitted = learned(true);
    assert!(
        bev_iou(&refitted, &car) > 0.85 && yaw_error(refitted.yaw, car.yaw) < 0.05,
        "refitted {refitted:?} against the car {car:?} (IoU {:.3})",
        bev_iou(&refitted, &car)
    );
    // The head's score, times the support of all its voters, strays included.
    let voters = frame.points.len() as f32;
    let score = 0.9 * voters / (voters + lidarflow::detect::SUPPORT);
    assert!((refitted.score - score).abs() < 1e-5, "{refitted:?}, not {score}");
    assert_eq!(refitted.class, 1);
}

#[test]
fn a_car_the_merge_joined_to_a_larger_wall_is_still_an_object_scored_by_its_share() {
    const CAR: u16 = 1;
    const BUILDING: u16 = 13;
    let car = boxed([10.0, 5.0, 0.8], [4.2, 1.8, 1.55], 0.0);
    let mut points = sample_surface(&car, 0.1, false);
    let n_car = points.len();
    // A wall 1 m beyond the car's far side, longer and with more points than the car.
    for i in 0..300 {
        for k in 0..10 {
            points.push([4.0 + 0.04 * i as f32, 6.9, 0.3 * k as f32]);
        }
    }
    let n = points.len();
    let (x, y): (Vec<f32>, Vec<f32>) = points.iter().map(|p| (p[0], p[1])).unzip();
    let semantic: Vec<u16> = (0..n).map(|i| if i < n_car { CAR } else { BUILDING }).collect();
    let segment = vec![3u32; n]; // the merge joined them
    let (instance, objects) = instances_of(
        &x,
        &y,
        &semantic,
        &segment,
        |c| c == CAR,
        car_size,
        InstanceConfig::default(),
    );
    assert_eq!(
        objects.len(),
        1,
        "{:?}",
        objects.iter().map(|o| o.points.len()).collect::<Vec<_>>()
    );
    assert_eq!(objects[0].class, CAR);
    assert_eq!(objects[0].points, (0..n_car as u32).collect::<Vec<_>>());
    assert!((objects[0].score - n_car as f32 / n as f32).abs() < 1e-6);
    assert!(instance[n_car..].iter().all(|&i| i == 0), "the wall is no object");
}

/// A cloud as `detect` gets it from `segment`: per point the network's class
/// (probability 0.8), its merged segment and its car probability (the thing
/// score, car everywhere).
#[derive(Default)]
struct LeaningScene {
    points: lidarflow::PointCloud,
    semantic: Vec<u16>,
    segment: Vec<u32>,
    car_probability: Vec<f32>,
}

impl LeaningScene {
    fn push(&mut self, q: [f32; 3], class: u16, segment: u32, car_probability: f32) {
        self.points.push(q[0], q[1], q[2], 0.5);
        self.semantic.push(class);
        self.segment.push(segment);
        self.car_probability.push(car_probability);
    }

    /// A 20 m × 10 m patch of ground points 0.5 m apart from `corner`.
    fn road(&mut self, corner: [f32; 2], class: u16, segment: u32, car_probability: f32) {
        for i in 0..40 {
            for j in 0..20 {
                let q = [corner[0] + 0.5 * i as f32, corner[1] + 0.5 * j as f32, 0.0];
                self.push(q, class, segment, car_probability);
            }
        }
    }

    /// `detect` on the scene with `candidates` and `source`, under a detection
    /// head that sees no object anywhere (no learned box), without the
    /// car-shaped groups: boxes and instances.
    fn detect(&self, candidates: f32, source: lidarflow::detect::BoxSource) -> (Vec<Box3>, Vec<u32>) {
        self.detect_with(candidates, source, false)
    }

    /// [`Self::detect`], with the car-shaped groups on or off.
    fn detect_with(
        &self,
        candidates: f32,
        source: lidarflow::detect::BoxSource,
        shapes: bool,
    ) -> (Vec<Box3>, Vec<u32>) {
        use lidarflow::detect::{annotate, DetectConfig};
        use lidarflow::frame::{ObjectVote, ThingScores};
        let classes = lidarflow::ClassTable::default();
        let n = self.points.len();
        let mut frame = lidarflow::Frame::new(0, 0, "velo_link", self.points.clone());
        let a = &mut frame.annotations;
        a.semantic = Some(self.semantic.clone());
        a.semantic_score = Some(vec![0.8; n]);
        a.segment = Some(self.segment.clone());
        a.thing_scores = Some(ThingScores {
            class: vec![classes.id("car").unwrap(); n],
            score: self.car_probability.clone(),
        });
        let nothing = ObjectVote {
            objectness: 0.0,
            center: [0.0; 3],
            size: [0.0; 3],
            yaw: 0.0,
        };
        a.object_votes = Some(vec![nothing; n]);
        let config = DetectConfig {
            candidates,
            source,
            shapes,
            ..DetectConfig::default()
        };
        annotate(&mut frame, &config, &classes).unwrap();
        (frame.annotations.boxes, frame.annotations.instance.unwrap())
    }
}

#[test]
fn a_car_the_network_leans_towards_without_calling_it_gets_a_candidate_box_ranked_after_the_called_one() {
    use lidarflow::detect::BoxSource;
    let classes = lidarflow::ClassTable::default();
    let (car, terrain, road) = (
        classes.id("car").unwrap(),
        classes.id("terrain").unwrap(),
        classes.id("road").unwrap(),
    );
    let called = boxed([10.0, 5.0, 0.8], [4.2, 1.8, 1.55], 0.3);
    let leaned = boxed([25.0, -6.0, 0.8], [4.2, 1.8, 1.55], -0.4);
    let mut scene = LeaningScene::default();
    // The called car (segment 1); the leaned-towards car, called terrain at car
    // probability 0.3 (segment 2); a road patch at car probability 0.05 (segment 3).
    for (b, class, seg, p) in [(&called, car, 1, 0.0), (&leaned, terrain, 2, 0.3)] {
        for q in sample_surface(b, 0.1, false) {
            scene.push(q, class, seg, p);
        }
    }
    let (n_called, n_leaned) = (
        sample_surface(&called, 0.1, false).len(),
        sample_surface(&leaned, 0.1, false).len(),
    );
    scene.road([-10.0, 10.0], road, 3, 0.05);
    let run = |candidates: f32| scene.detect(candidates, BoxSource::Fitted);
    let support = |n: usize| n as f32 / (n as f32 + lidarflow::detect::SUPPORT);
    let (off, _) = run(2.0);
    assert_eq!(off.len(), 1, "without candidates only the called car: {off:?}");
    let (boxes, instance) = run(0.2);
    assert_eq!(
        boxes.len(),
        2,
        "the called car and the candidate, not the road: {boxes:?}"
    );
    assert_eq!(boxes[0], off[0], "the called car's box comes first, unchanged");
    let candidate = &boxes[1];
    assert_eq!(candidate.class, car);
    assert_eq!(candidate.instance, 0, "a candidate names no instance");
    assert!(bev_iou(candidate, &leaned) > 0.9, "{candidate:?}");
    // Its whole segment leans to car (share 1), at probability 0.3, times its support.
    let want = 0.3 * support(n_leaned);
    assert!(
        (candidate.score - want).abs() < 1e-4,
        "score {} against {want}",
        candidate.score
    );
    assert!((boxes[0].score - 0.8 * support(n_called)).abs() < 1e-4);
    // The leaned-towards points keep the network's class: no instance.
    assert!(instance[n_called..n_called + n_leaned].iter().all(|&i| i == 0));
    assert!(instance[..n_called].iter().all(|&i| i == instance[0] && i > 0));
    // Below the road's probability threshold nothing more: at 0.04 the road patch is a candidate too.
    let (low, _) = run(0.04);
    assert_eq!(low.len(), 3, "{low:?}");
}

#[test]
fn a_car_called_car_only_in_part_is_boxed_from_every_point_leaning_to_car() {
    use lidarflow::detect::BoxSource;
    let classes = lidarflow::ClassTable::default();
    let (car, terrain, road) = (
        classes.id("car").unwrap(),
        classes.id("terrain").unwrap(),
        classes.id("road").unwrap(),
    );
    // A car ahead, seen from behind and from one side. The network calls its
    // far half car and its near half terrain at car probability 0.3; one segment.
    let truth = boxed([14.0, 1.5, 0.78], [4.2, 1.8, 1.55], 0.0);
    let mut scene = LeaningScene::default();
    for q in sample_surface(&truth, 0.1, true) {
        let far = q[0] >= truth.center[0];
        scene.push(q, if far { car } else { terrain }, 1, if far { 0.9 } else { 0.3 });
    }
    let on_car = scene.points.len();
    // The road around it.
    scene.road([5.0, -4.0], road, 2, 0.0);
    let run = |candidates: f32| scene.detect(candidates, BoxSource::Fitted);
    let (called_only, _) = run(2.0);
    assert_eq!(called_only.len(), 1, "{called_only:?}");
    let part = bev_iou(&called_only[0], &truth);
    assert!(
        part < 0.6,
        "from the far half alone the box grows past the car: IoU {part}"
    );
    let (boxes, instance) = run(0.2);
    assert_eq!(boxes.len(), 1, "one object, not a car and a candidate: {boxes:?}");
    let whole = bev_iou(&boxes[0], &truth);
    assert!(
        whole > 0.8,
        "from both halves the box is the car's: IoU {whole}, {:?}",
        boxes[0]
    );
    assert_eq!(boxes[0].class, car);
    // The instance labels the points called car, and the box names it.
    let id = boxes[0].instance;
    assert!(id > 0);
    for (i, (&got, &class)) in instance.iter().zip(&scene.semantic).take(on_car).enumerate() {
        let want = if class == car { id } else { 0 };
        assert_eq!(got, want, "point {i}");
    }
    // With learned boxes only, the head finding nothing, the same box comes as a candidate.
    let (learned, _) = scene.detect(0.2, BoxSource::Learned);
    assert_eq!(learned, boxes);
    assert!(scene.detect(2.0, BoxSource::Learned).0.is_empty());
}

/// A far object of yaw 0 on the ground (z 0) as a sensor at the origin scans
/// it: its rear face and its side towards the sensor, points 0.25 m apart on
/// three scan lines, 0.5, 1 and 1.45 m up (and never above its top).
fn scanned(b: &Box3) -> Vec<[f32; 3]> {
    let [cx, cy, _] = b.center;
    let [l, w, h] = b.size;
    let (rear, side) = (cx - l / 2.0, if cy > 0.0 { cy - w / 2.0 } else { cy + w / 2.0 });
    let steps = |from: f32, span: f32| (0..=(span / 0.25).round() as usize).map(move |k| from + 0.25 * k as f32);
    let mut out = Vec::new();
    for z in [0.5f32, 1.0, 1.45].into_iter().filter(|&z| z <= h) {
        out.extend(steps(cy - w / 2.0, w).map(|y| [rear, y, z]));
        out.extend(steps(rear + 0.25, l - 0.25).map(|x| [x, side, z]));
    }
    out
}

#[test]
fn car_shaped_groups_complete_a_far_car_called_pole_in_part_and_box_one_called_vegetation() {
    use lidarflow::detect::BoxSource;
    let classes = lidarflow::ClassTable::default();
    let id = |name: &str| classes.id(name).unwrap();
    let (car, pole, vegetation, building, road) = (id("car"), id("pole"), id("vegetation"), id("building"), id("road"));
    // A far car seen from behind and one side, sparsely: the network calls its
    // far half car and its near half pole (segment 1).
    let partly = boxed([40.0, 1.5, 0.78], [4.2, 1.8, 1.55], 0.0);
    let mut scene = LeaningScene::default();
    let mut called = 0;
    for q in scanned(&partly) {
        let far = q[0] >= partly.center[0];
        called += far as usize;
        scene.push(q, if far { car } else { pole }, 1, if far { 0.9 } else { 0.0 });
    }
    assert!(called < 30, "a far car's object: {called} points");
    // A car called vegetation, at car probability 0.02 (segment 2).
    let unseen = boxed([35.0, -2.5, 0.78], [4.2, 1.8, 1.55], 0.0);
    let first_unseen = scene.points.len();
    for q in scanned(&unseen) {
        scene.push(q, vegetation, 2, 0.02);
    }
    let standing = scene.points.len() - first_unseen;
    // A wall 10 m long called building (segment 3), and the road under all of them.
    for q in scanned(&boxed([40.0, 5.0, 1.0], [10.0, 0.3, 2.0], 0.0)) {
        scene.push(q, building, 3, 0.0);
    }
    scene.road([30.0, -4.0], road, 4, 0.0);
    let cars = |shapes: bool| -> Vec<Box3> {
        let (boxes, _) = scene.detect_with(2.0, BoxSource::Fitted, shapes);
        boxes.into_iter().filter(|b| b.class == car).collect()
    };
    let before = cars(false);
    assert_eq!(before.len(), 1, "without shapes only the called half: {before:?}");
    let part = bev_iou(&before[0], &partly);
    let after = cars(true);
    assert_eq!(
        after.len(),
        2,
        "the completed car and the candidate, not the wall: {after:?}"
    );
    let whole = bev_iou(&after[0], &partly);
    assert!(
        whole > 0.8 && whole > part + 0.2,
        "completed: IoU {whole} against {part} from the called half"
    );
    assert!(after[0].instance > 0, "the completed car keeps its instance");
    let candidate = &after[1];
    assert!(bev_iou(candidate, &unseen) > 0.8, "{candidate:?}");
    assert_eq!(candidate.instance, 0, "a candidate names no instance");
    let support = standing as f32 / (standing as f32 + lidarflow::detect::SUPPORT);
    assert!(
        (candidate.score - 0.02 * support).abs() < 1e-5,
        "scored by its mean car probability times its support: {} against {}",
        candidate.score,
        0.02 * support
    );
}

#[test]
fn a_far_car_seen_front_on_with_no_ground_near_is_boxed_from_its_face_across_the_bonnet() {
    use lidarflow::detect::BoxSource;
    let classes = lidarflow::ClassTable::default();
    let (car, vegetation, road) = (
        classes.id("car").unwrap(),
        classes.id("vegetation").unwrap(),
        classes.id("road").unwrap(),
    );
    // An oncoming car 70 m ahead, as the far scan lines see it: four points on
    // its front face low down, and nine on its windscreen a bonnet's length
    // (1.3 m) behind; the bonnet between them is never hit. The network calls
    // it vegetation at car probability 0.02.
    let truth = boxed([70.0, 1.75, 0.78], [4.2, 1.8, 1.55], std::f32::consts::PI);
    let face = truth.center[0] - truth.size[0] / 2.0;
    let mut scene = LeaningScene::default();
    for y in [0.9, 1.45, 2.05, 2.6] {
        scene.push([face, y, 0.5], vegetation, 1, 0.02);
    }
    for k in 0..9 {
        scene.push([face + 1.3, 0.95 + 0.2 * k as f32, 1.3], vegetation, 1, 0.02);
    }
    // Ground near the sensor and 25 m beyond the car, none within 10 m of it.
    scene.road([0.0, -5.0], road, 2, 0.0);
    scene.road([95.0, -5.0], road, 3, 0.0);
    let (boxes, _) = scene.detect_with(2.0, BoxSource::Fitted, true);
    let cars: Vec<&Box3> = boxes.iter().filter(|b| b.class == car).collect();
    assert_eq!(cars.len(), 1, "{boxes:?}");
    // The windscreen's row alone, grown to a car from its own near side, overlaps by 0.48.
    let iou = bev_iou(cars[0], &truth);
    assert!(iou > 0.8, "grown from the front face: IoU {iou}, {:?}", cars[0]);
}

#[test]
fn a_far_car_of_a_dozen_points_is_not_stretched_by_one_stray_road_point() {
    // A car 50 m ahead, end-on: the sensor sees its rear face, three scan lines
    // of four points; and one road point 1.5 m in front that the network called car.
    let truth = boxed([50.0, 2.0, 0.78], [4.2, 1.8, 1.55], 0.0);
    let rear = truth.center[0] - truth.size[0] / 2.0;
    let mut points: Vec<[f32; 3]> = Vec::new();
    for z in [0.4, 0.9, 1.4] {
        for y in [1.1, 1.7, 2.3, 2.9] {
            points.push([rear, y, z]);
        }
    }
    points.push([rear - 1.5, 2.0, 0.0]);
    let b = fit_box(&points, FitMode::Oriented, typical_size("car"), Some(0.0)).unwrap();
    let iou = bev_iou(&b, &truth);
    assert!(
        iou > 0.9,
        "the box grows from the rear face, not from the stray: IoU {iou}, {b:?}"
    );
}
