//! `lidarflow bench detect`: instances and fitted boxes per frame on held-out
//! simulated drives, timed, and their box AP by `lidarflow eval`'s rules. The
//! classes come from the truth, so the rows measure the stage itself (the
//! network's share is `bench segment`): over the merge's segments, over the
//! truth's own instances (the fitter alone), and the axis-aligned fit as the
//! peer in the same run.

use std::time::Instant;

use super::median;
use super::merge::{sim_frames, REPORT_SEEDS};
use lidarflow::detect::{annotate, DetectConfig, FitMode};
use lidarflow::error::Result;
use lidarflow::eval::boxes::BoxFrame;
use lidarflow::eval::logs::{box_figures, box_table};
use lidarflow::frame::{ClassTable, Frame};
use lidarflow::merge::MergeConfig;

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
    let mut times = Vec::with_capacity(frames.len());
    let mut boxed = Vec::with_capacity(frames.len());
    for f in frames {
        let mut f = f.clone();
        let truth = f.truth.as_ref().expect("simulated frames have truth");
        f.annotations.semantic = truth.semantic.clone();
        f.annotations.semantic_score = None;
        if segments == Segments::TruthInstances {
            f.annotations.segment = truth.instance.clone();
        }
        let t0 = Instant::now();
        annotate(&mut f, &config, classes)?;
        times.push(t0.elapsed().as_secs_f64() * 1e3);
        boxed.extend(BoxFrame::of(&f.annotations.boxes, &f));
    }
    Ok((box_table(&box_figures(&boxed, classes)), median(times)))
}

/// Run the benchmark over `count` frames of the held-out seeds.
pub fn run(count: usize) -> Result<String> {
    let classes = ClassTable::default();
    let mut frames = sim_frames(&REPORT_SEEDS, count, 20)?;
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
    Ok(out)
}
