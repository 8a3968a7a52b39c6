//! `lidarflow bench segment`: inference ms per frame of each backbone on each
//! CPU backend (layout, network, labels back to points, total), and training
//! steps per second, on a real KITTI sweep (or a simulated frame).

use std::path::PathBuf;
use std::time::Instant;

use super::median;
use lidarflow::convert::kitti::{read_velodyne, without_no_returns};
use lidarflow::error::Result;
use lidarflow::eval::pseudo_label_quality;
use lidarflow::frame::{ClassTable, Frame};
use lidarflow::geometry::GeometryConfig;
use lidarflow::learn::dataset::{load, DataSpec, FrontEnd, TrainingFrame};
use lidarflow::learn::detection::{votes_of_points, PixelRays};
use lidarflow::learn::model::{ModelCard, SegmentModel};
use lidarflow::learn::range_image::RangeView;
use lidarflow::learn::range_net::{LevelTimes, PackedRangeNet};
use lidarflow::learn::train::{cluster_distributions, TrainConfig, Trainer};
use lidarflow::learn::{cpu_device, inference_model};
use lidarflow::sim::{SimConfig, Simulator};
use lidarflow::weak_labels::LabelCount;

/// What `lidarflow bench segment` measures.
#[derive(Debug, Clone)]
pub struct SegmentBench {
    /// A KITTI velodyne sweep (default: a simulated HDL-64 frame).
    pub kitti: Option<PathBuf>,
    /// A model directory (default: fresh weights of the shipped shape; speed does not depend on them).
    pub model: Option<PathBuf>,
    /// Inference repetitions per backend (median reported).
    pub runs: usize,
    /// Training steps timed on Flex (NdArray gets a third of them, at least one).
    pub steps: usize,
    /// Drive logs on which to measure the pseudo labels before and after the
    /// merge reads the model's cluster distributions (M_seg).
    pub pseudo: Vec<PathBuf>,
    /// Every n-th frame of those logs.
    pub stride: usize,
}

/// Run the benchmark; returns the report.
pub fn run(b: &SegmentBench) -> Result<String> {
    let classes = ClassTable::default();
    let things = classes.things();
    let mut frame = match &b.kitti {
        Some(path) => {
            let (points, _) = without_no_returns(&read_velodyne(path)?);
            Frame::new(0, 0, "velo_link", points)
        }
        None => {
            let config = SimConfig {
                labels: LabelCount::Count(20),
                ..Default::default()
            };
            Simulator::new(config, &classes).frame(0)
        }
    };
    let source = b
        .kitti
        .as_ref()
        .map_or("a simulated HDL-64 frame".to_string(), |p| p.display().to_string());
    lidarflow::geometry::annotate(&mut frame, GeometryConfig::default());
    let a = &frame.annotations;
    let (normals, curvature) = (
        a.normals.clone().unwrap_or_default(),
        a.curvature.clone().unwrap_or_default(),
    );
    let mut out = format!(
        "segment inference, {source} ({} points), {} threads, median of {}\n\
         | backbone | backend | units | layout + features ms | network ms | labels (and votes) to points ms | total ms |\n|---|---|---|---|---|---|---|\n",
        frame.points.len(),
        rayon::current_num_threads(),
        b.runs
    );
    let mut levels = String::new();
    // The given model (or fresh `range` weights), and fresh weights of the other backbone.
    let given = b
        .model
        .as_ref()
        .map(|dir| SegmentModel::load(dir, &cpu_device("flex")?, &classes))
        .transpose()?;
    let first = given.as_ref().map_or("range", |m| m.card.net.backbone());
    for backbone in [first, if first == "range" { "fgnet" } else { "range" }] {
        let backends: &[&str] = if backbone == "range" {
            &["direct", "flex", "ndarray"]
        } else {
            &["flex", "ndarray"]
        };
        for &backend in backends {
            let model = inference_model(backend, |device| match (&b.model, backbone == first) {
                (Some(dir), true) => SegmentModel::load(dir, device, &classes),
                _ => Ok(fresh_model(backbone, &classes, device)),
            })?;
            let mut times = [Vec::new(), Vec::new(), Vec::new(), Vec::new()];
            let mut units = 0;
            for run in 0..=b.runs {
                let t0 = Instant::now();
                let layout = model.lay_out(&frame.points, frame.sensor_origin);
                units = layout.units();
                let features = layout.features(&frame.points, Some(&normals), Some(&curvature));
                let t1 = Instant::now();
                let prediction = model.classify_units(&layout, features, &things);
                let t2 = Instant::now();
                let labels = model.labels_to_points(&layout, &prediction);
                // A model with the detection head also turns its output into each point's vote.
                let votes = prediction
                    .detection
                    .as_deref()
                    .zip(layout.image())
                    .map(|(d, image)| votes_of_points(d, image, &PixelRays::of(image, &frame.points)));
                let t3 = Instant::now();
                assert!(votes.is_none_or(|v| v.len() == frame.points.len()));
                assert_eq!(labels.0.len(), frame.points.len());
                if run > 0 {
                    // The first run warms the backend's allocator and kernels up.
                    for (k, (from, to)) in [(t0, t1), (t1, t2), (t2, t3), (t0, t3)].into_iter().enumerate() {
                        times[k].push(to.duration_since(from).as_secs_f64() * 1e3);
                    }
                }
            }
            let [f, n, l, t] = times.map(median);
            out += &format!("| {backbone} | {backend} | {units} | {f:.1} | {n:.1} | {l:.1} | {t:.1} |\n");
            if let Some(packed) = &model.packed {
                levels = by_level(packed, &model, &frame, &normals, &curvature, b.runs);
            }
        }
    }
    out += &levels;

    // Training: steps per second on one simulated frame and its augmented copy.
    let sim = Simulator::new(
        SimConfig {
            labels: LabelCount::Count(20),
            ..Default::default()
        },
        &classes,
    );
    out += "\ntraining (one frame + its augmented copy per step, all six losses)\n\
            | backbone | backend | steps | s per step | frames per s |\n|---|---|---|---|---|\n";
    for backbone in ["range", "fgnet"] {
        let config = TrainConfig {
            backbone: backbone.into(),
            ..TrainConfig::default()
        };
        let front = FrontEnd {
            net: config.net(classes.len() - 1)?,
            ..FrontEnd::default()
        };
        let training = TrainingFrame::prepare(sim.frame(0), &front, "sim#0".into())?;
        for (backend, steps) in [("flex", b.steps.max(1)), ("ndarray", (b.steps / 3).max(1))] {
            let device = cpu_device(backend)?;
            let mut trainer = Trainer::new(config.clone(), &classes, &device)?;
            trainer.step(&training, 1e-3); // warm-up
            let t = Instant::now();
            for _ in 0..steps {
                trainer.step(&training, 1e-3);
            }
            let per_step = t.elapsed().as_secs_f64() / steps as f64;
            out += &format!(
                "| {backbone} | {backend} | {steps} | {per_step:.2} | {:.2} |\n",
                1.0 / per_step
            );
        }
    }
    if !b.pseudo.is_empty() {
        out += &pseudo_labels_with_mseg(b, &classes)?;
    }
    Ok(out)
}

/// The direct network's time by level (medians of `runs` passes), as a table.
fn by_level(
    packed: &PackedRangeNet,
    model: &SegmentModel,
    frame: &Frame,
    normals: &[[f32; 3]],
    curvature: &[f32],
    runs: usize,
) -> String {
    let view = model.card.view;
    let image = view.project(&frame.points, frame.sensor_origin);
    let features = image.features(&frame.points, Some(normals), Some(curvature));
    let passes: Vec<LevelTimes> = (0..=runs)
        .map(|_| packed.forward(&features, view.rows, view.cols).times)
        .skip(1) // warm-up
        .collect();
    let widths = model.card.net.widths();
    let mut out = format!(
        "\ndirect network by level, median of {runs}\n| level | image | channels | encoder ms | decoder ms |\n|---|---|---|---|---|\n"
    );
    for (level, &width) in widths.iter().enumerate() {
        let encoder = median(passes.iter().map(|t| t.encoder[level]).collect());
        let decoder = passes[0].decoder.get(level).map_or("-".to_string(), |_| {
            format!("{:.1}", median(passes.iter().map(|t| t.decoder[level]).collect()))
        });
        out += &format!(
            "| {level} | {} × {} | {width} | {encoder:.1} | {decoder} |\n",
            view.rows >> level,
            view.cols >> level
        );
    }
    let heads = median(passes.iter().map(|t| t.heads).collect());
    let layout = median(passes.iter().map(|t| t.layout).collect());
    out += &format!(
        "heads (logits{}) {heads:.1} ms, layout in and out {layout:.1} ms\n",
        if model.card.net.detection() {
            " and detection"
        } else {
            ""
        }
    );
    out
}

/// Pseudo-label coverage and precision of the merge alone and with M_seg from
/// the model's cluster head, at a few semantic weights, on drive logs.
fn pseudo_labels_with_mseg(b: &SegmentBench, classes: &ClassTable) -> Result<String> {
    let device = cpu_device("flex")?;
    let dir = b
        .model
        .as_ref()
        .ok_or_else(|| lidarflow::Error::msg("--pseudo needs --model (the cluster head to read)"))?;
    let model = SegmentModel::load(dir, &device, classes)?;
    let front = FrontEnd {
        view: model.card.view,
        net: model.card.net.clone(),
        ..FrontEnd::default()
    };
    let spec = DataSpec {
        logs: b.pseudo.clone(),
        stride: b.stride.max(1),
        resample: None,
        seed: 0,
        full: false,
        share_clicks: lidarflow::learn::shared_clicks::ShareClicks::Off,
        share_from: lidarflow::learn::shared_clicks::ShareFrom::Trained,
    };
    let mut frames = load(&spec, &front, |_| {})?;
    // (a, self-label probability): the merge alone, M_seg at two weights, and
    // M_seg with the unclicked segments labelled where the cluster head is sure.
    let settings = [(0.0f32, 0.0f32), (0.25, 0.0), (0.5, 0.0), (0.25, 0.9)];
    let mut sums = vec![(0f64, 0f64); settings.len()];
    for frame in &mut frames {
        let truth = frame
            .truth
            .clone()
            .ok_or_else(|| lidarflow::Error::msg(format!("{}: no per-point truth", frame.origin)))?;
        let distributions = cluster_distributions(&model.net, &device, frame);
        for (k, &(a, self_label)) in settings.iter().enumerate() {
            frame.regrow(&front, &distributions, a, self_label);
            let (coverage, precision) = pseudo_label_quality(&frame.pseudo_labels(), &truth);
            sums[k].0 += coverage;
            sums[k].1 += precision;
        }
    }
    let n = frames.len().max(1) as f64;
    let mut out = format!(
        "\npseudo labels of the merge, {} frames of {} (weak labels of the logs), M_seg from {}\n\
         | semantic weight a | unclicked segments labelled | coverage | precision |\n|---|---|---|---|\n",
        frames.len(),
        b.pseudo
            .iter()
            .map(|p| p.display().to_string())
            .collect::<Vec<_>>()
            .join(", "),
        dir.display()
    );
    for (k, &(a, self_label)) in settings.iter().enumerate() {
        let weight = if a == 0.0 {
            "0 (geometry only)".to_string()
        } else {
            format!("{a}")
        };
        let labelled = if self_label > 0.0 {
            format!("where the cluster head gives ≥ {self_label}")
        } else {
            "no".to_string()
        };
        out += &format!(
            "| {weight} | {labelled} | {:.3} | {:.3} |\n",
            sums[k].0 / n,
            sums[k].1 / n
        );
    }
    Ok(out)
}

/// Untrained weights of the shipped shape of `backbone` (timing does not depend on the values).
fn fresh_model(backbone: &str, classes: &ClassTable, device: &burn::tensor::Device) -> SegmentModel {
    let net = TrainConfig {
        backbone: backbone.into(),
        ..TrainConfig::default()
    }
    .net(classes.len() - 1)
    .expect("both backbones build");
    SegmentModel {
        card: ModelCard::new(
            net.clone(),
            RangeView::HDL64,
            classes,
            serde_json::Value::Null,
            Vec::new(),
        ),
        net: net.init(device),
        device: device.clone(),
        packed: None,
    }
}
