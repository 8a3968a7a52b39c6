//! Region-expansion quality on simulated frames against their ground truth:
//! clusters per frame, class and instance purity, pseudo-label coverage and
//! precision from the weak labels; and its time per frame.

use std::time::Instant;

use super::median;
use lidarflow::cluster::{expand, ExpandConfig};
use lidarflow::error::Result;
use lidarflow::eval::{pseudo_label_quality, segment_purity};
use lidarflow::frame::{ClassTable, Frame};
use lidarflow::geometry::{annotate, GeometryConfig};
use lidarflow::sim::{SimConfig, Simulator};
use lidarflow::weak_labels::LabelCount;

/// Figures of one configuration over a set of frames.
#[derive(Debug, Clone, Copy, Default)]
pub struct Quality {
    /// Clusters per frame (mean).
    pub clusters: f64,
    /// Share of the points with a truth class whose cluster's majority class is theirs
    /// (unlabelled truth left out, as in `lidarflow eval`).
    pub class_purity: f64,
    /// The same for the truth instances.
    pub instance_purity: f64,
    /// Share of the points with a truth class that have a pseudo label.
    pub coverage: f64,
    /// Share of pseudo-labelled points labelled correctly.
    pub precision: f64,
    /// Expansion time per frame, ms (median).
    pub ms: f64,
}

/// Simulated frames (seed 0) with their geometry, ready for expansion.
pub fn frames(count: u64, labels: usize) -> Vec<Frame> {
    let classes = ClassTable::default();
    let sim = Simulator::new(
        SimConfig {
            frames: count * 5,
            labels: LabelCount::Count(labels),
            ..Default::default()
        },
        &classes,
    );
    // Every fifth frame: 5 m apart, so the frames are not near-copies.
    (0..count)
        .map(|i| {
            let mut f = sim.frame(i * 5);
            annotate(&mut f, GeometryConfig::default());
            f
        })
        .collect()
}

/// Evaluate one configuration.
pub fn evaluate(frames: &[Frame], config: ExpandConfig) -> Quality {
    let mut q = Quality::default();
    let mut times = Vec::new();
    let mut points = 0usize;
    let (mut cp, mut ip, mut cov, mut prec) = (0.0, 0.0, 0.0, 0.0);
    for f in frames {
        let a = &f.annotations;
        let t = Instant::now();
        let e = expand(
            a.knn.as_ref().unwrap(),
            a.normals.as_ref().unwrap(),
            a.curvature.as_ref().unwrap(),
            a.surface_flags.as_deref(),
            &f.weak_labels,
            config,
        );
        times.push(t.elapsed().as_secs_f64() * 1e3);
        let truth = f.truth.as_ref().unwrap();
        let semantic = truth.semantic.as_ref().unwrap();
        // Unlabelled truth is left out, as `lidarflow eval` leaves it out.
        let pure = segment_purity(&e.cluster, semantic, truth.instance.as_ref().unwrap());
        let n = pure.points as f64;
        points += pure.points;
        cp += pure.class * n;
        ip += pure.instance * n;
        let (c, p) = pseudo_label_quality(&e.pseudo_labels, semantic);
        cov += c * n;
        prec += p * n;
        q.clusters += e.clusters() as f64 / frames.len() as f64;
    }
    let n = points as f64;
    Quality {
        class_purity: cp / n,
        instance_purity: ip / n,
        coverage: cov / n,
        precision: prec / n,
        ms: median(times),
        ..q
    }
}

fn row(name: &str, c: ExpandConfig, q: Quality) -> String {
    format!(
        "{:<10} {:>6.1} {:>6.2} {:>3} {:>10.0} {:>8.4} {:>8.4} {:>9.4} {:>9.4} {:>7.1}\n",
        name,
        c.angle_deg,
        c.curvature,
        c.k,
        q.clusters,
        q.class_purity,
        q.instance_purity,
        q.coverage,
        q.precision,
        q.ms
    )
}

/// The report: both profiles, and with `grid` a sweep of γ, σ and k.
pub fn run(count: u64, labels: usize, grid: bool) -> Result<String> {
    let frames = frames(count, labels);
    let mut out = format!(
        "expand: {count} simulated frames (seed 0), {labels} weak labels per frame\n\
         {:<10} {:>6} {:>6} {:>3} {:>10} {:>8} {:>8} {:>9} {:>9} {:>7}\n",
        "profile", "γ °", "σ", "k", "clusters", "class-p", "inst-p", "coverage", "precision", "ms"
    );
    for (name, c) in [("indoor", ExpandConfig::INDOOR), ("outdoor", ExpandConfig::OUTDOOR)] {
        out += &row(name, c, evaluate(&frames, c));
    }
    if grid {
        out += "\nsweep:\n";
        for k in [8, 16] {
            for angle in [3.0, 5.0, 8.0, 10.0, 15.0, 20.0] {
                for curvature in [0.02, 0.05, 0.1, 0.35] {
                    let c = ExpandConfig {
                        angle_deg: angle,
                        curvature,
                        seed_fraction: 0.002,
                        k,
                    };
                    out += &row("", c, evaluate(&frames, c));
                }
            }
        }
    }
    Ok(out)
}
