//! `lidarflow bench detect`: instances and fitted boxes per frame on held-out
//! simulated drives, timed, and their box AP by `lidarflow eval`'s rules. The
//! classes come from the truth, so the rows measure the stage itself (the
//! network's share is `bench segment`): over the merge's segments, over the
//! truth's own instances (the fitter alone), and the axis-aligned fit as the
//! peer in the same run. With `--model` (one trained with `--task detect`),
//! also over the network's own classes and votes: fitted, learned and both
//! boxes, so the rows with the head's cost from `bench segment` give all that
//! detection adds beyond the segmentation network.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use super::median;
use super::merge::{sim_frames, REPORT_SEEDS};
use lidarflow::cluster::ExpandConfig;
use lidarflow::detect::{annotate, BoxSource, DetectConfig, FitMode};
use lidarflow::error::{Error, Result};
use lidarflow::eval::boxes::BoxFrame;
use lidarflow::eval::logs::{box_figures, box_table};
use lidarflow::frame::{ClassTable, Frame};
use lidarflow::learn::region_vote::RegionVote;
use lidarflow::learn::{inference_model, SegmentModel};
use lidarflow::merge::MergeConfig;
use lidarflow::ops::SegmentStage;
use lidarflow::runtime::Operator;

/// Segments the detect stage groups: the merge's, or the truth's instances.
#[derive(Clone, Copy, PartialEq)]
enum Segments {
    Merged,
    TruthInstances,
}

/// One row: detect over `frames` with truth classes; the table and the median ms.
fn row(frames: &[Frame], segments: Segments, mode: FitMode, classes: &ClassTable) -> Result<(String, f64)> {
    let config = DetectConfig {
        mode,
        ..DetectConfig::default()
    };
    timed_detect(frames, &config, classes, |f| {
        let truth = f.truth.as_ref().expect("simulated frames have truth");
        f.annotations.semantic = truth.semantic.clone();
        f.annotations.semantic_score = None;
        if segments == Segments::TruthInstances {
            f.annotations.segment = truth.instance.clone();
        }
    })
}

/// Detect with `config` over a copy of each frame, `prepare`d first (untimed):
/// the box table and the median ms.
fn timed_detect(
    frames: &[Frame],
    config: &DetectConfig,
    classes: &ClassTable,
    prepare: impl Fn(&mut Frame),
) -> Result<(String, f64)> {
    let mut times = Vec::with_capacity(frames.len());
    let mut boxed = Vec::with_capacity(frames.len());
    for f in frames {
        let mut f = f.clone();
        prepare(&mut f);
        let t0 = Instant::now();
        annotate(&mut f, config, classes)?;
        times.push(t0.elapsed().as_secs_f64() * 1e3);
        boxed.extend(BoxFrame::of(&f.annotations.boxes, &f));
    }
    Ok((box_table(&box_figures(&boxed, classes)), median(times)))
}

/// Run the benchmark over `count` frames of the held-out seeds, and over the
/// network's output where `model` is given.
pub fn run(count: usize, model: Option<&Path>) -> Result<String> {
    let classes = ClassTable::default();
    // Loaded first, so a wrong directory fails before the frames are made.
    let model = model
        .map(|dir| head_model(dir, &classes).map(|m| (dir, m)))
        .transpose()?;
    let mut frames = sim_frames(&REPORT_SEEDS, count, 20, ExpandConfig::OUTDOOR)?;
    let merge = MergeConfig::outdoor();
    for f in &mut frames {
        lidarflow::merge::annotate(f, &merge, &classes)?;
    }
    let mut out = format!(
        "detect: {} simulated frames of seeds {REPORT_SEEDS:?}, classes from the truth (the network's cost is `bench segment`)\n",
        frames.len()
    );
    for (name, segments, mode) in [
        (
            "merged segments (20 clicks), oriented fit",
            Segments::Merged,
            FitMode::Oriented,
        ),
        (
            "truth instances, oriented fit",
            Segments::TruthInstances,
            FitMode::Oriented,
        ),
        (
            "truth instances, axis-aligned fit (peer)",
            Segments::TruthInstances,
            FitMode::AxisAligned,
        ),
    ] {
        let (table, ms) = row(&frames, segments, mode, &classes)?;
        out += &format!("\n{name}: instances + boxes {ms:.2} ms per frame (median)\n{table}");
    }
    if let Some((dir, model)) = &model {
        out += &network_rows(&mut frames, dir, model, &classes)?;
    }
    Ok(out)
}

/// The model in `dir` for inference, which must have the detection head.
fn head_model(dir: &Path, classes: &ClassTable) -> Result<SegmentModel> {
    let model = inference_model("direct", |device| SegmentModel::load(dir, device, classes))?;
    if !model.card.net.detection() {
        return Err(Error::msg(format!(
            "{}: this model has no detection head (train one with `lidarflow train --task detect`)",
            dir.display()
        )));
    }
    Ok(model)
}

/// Detect over the classes, scores and votes of `model` (loaded from `dir`),
/// with each source of boxes: the table and the median ms of each.
fn network_rows(frames: &mut [Frame], dir: &Path, model: &SegmentModel, classes: &ClassTable) -> Result<String> {
    // The `segment` operator itself, as the shipped pipelines run it: voted over the clusters.
    let mut segment = SegmentStage {
        region_vote: RegionVote::Clusters,
        ..SegmentStage::new(model.clone(), Arc::new(classes.clone()))
    };
    for f in frames.iter_mut() {
        *f = segment.process(std::mem::take(f))?;
    }
    let mut out = format!(
        "\nthe network's classes and votes ({}; the head's own cost is `bench segment --model` with and without it):\n",
        dir.display()
    );
    for (name, source) in [
        ("fitted", BoxSource::Fitted),
        ("learned", BoxSource::Learned),
        ("both", BoxSource::Both),
    ] {
        let config = DetectConfig {
            source,
            ..DetectConfig::default()
        };
        let (table, ms) = timed_detect(frames, &config, classes, |_| {})?;
        out += &format!("\n{name} boxes: instances + boxes {ms:.2} ms per frame (median)\n{table}");
    }
    Ok(out)
}
