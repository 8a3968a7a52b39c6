//! Merge quality and speed: clusters before and segments after, class and
//! instance purity, pseudo-label coverage and precision before and after (and
//! class by class for the outdoor profile), ms per frame. On simulated frames
//! of seeds the tuning never saw, on the real off-road frames (tuning
//! sequences apart from reported ones) and on the KITTI sweeps (no truth:
//! segments and ms only).

use std::path::{Path, PathBuf};
use std::time::Instant;

use super::median;
use lidarflow::cluster::ExpandConfig;
use lidarflow::convert::kitti::{read_semantic_labels, read_velodyne, without_no_returns};
use lidarflow::error::{Error, Result};
use lidarflow::eval::{pseudo_label_quality, segment_purity, Confusion};
use lidarflow::frame::{ClassTable, Frame, GroundTruth};
use lidarflow::geometry::GeometryConfig;
use lidarflow::merge::{
    cluster_graph, AbsorbRule, ClusterExtras, MergeConfig, Pair, Term, Thresholds, HEIGHT_NORMAL_WEIGHT,
};
use lidarflow::rng::Rng;
use lidarflow::sim::{SimConfig, Simulator};
use lidarflow::weak_labels::{sample_weak_labels, LabelCount};

/// Seeds the outdoor profile was tuned on; never reported.
pub const TUNING_SEEDS: [u64; 2] = [100, 101];
/// Seeds reported (never tuned on).
pub const REPORT_SEEDS: [u64; 4] = [200, 201, 202, 203];
/// Off-road sequences tuned on; the others are reported.
pub const OFFROAD_TUNING: [&str; 3] = ["01", "02", "03"];

/// What `lidarflow bench merge` measures.
#[derive(Debug, Clone)]
pub struct MergeBench {
    /// Simulated frames per label count.
    pub frames: usize,
    /// Weak labels per frame.
    pub labels: Vec<usize>,
    /// Sweep the terms and thresholds on the tuning seeds and sequences instead.
    pub tune: bool,
    /// `sequences/` of the off-road data (SemanticKITTI layout).
    pub offroad: Option<PathBuf>,
    /// KITTI velodyne sweeps.
    pub kitti: Vec<PathBuf>,
}

/// Figures of one configuration over a set of frames.
#[derive(Debug, Clone, Default)]
pub struct Quality {
    /// Clusters per frame (mean).
    pub clusters: f64,
    /// Segments per frame (mean).
    pub segments: f64,
    /// Points per segment (mean over frames).
    pub segment_size: f64,
    /// Share of the points with a truth class whose segment's majority class is theirs
    /// (unlabelled truth left out, as in `lidarflow eval`).
    pub class_purity: f64,
    /// The same for the truth instances.
    pub instance_purity: f64,
    /// Pseudo-label coverage and precision of the expansion.
    pub before: (f64, f64),
    /// Pseudo-label coverage and precision of the merge.
    pub after: (f64, f64),
    /// Merge time per frame, ms (median).
    pub ms: f64,
    /// The merge's pseudo labels against the truth (unlabelled truth ignored;
    /// pseudo label 0 = none), over the frames with truth.
    pub pseudo_confusion: Option<Confusion>,
    /// Weak labels per class id.
    pub clicks: Vec<u64>,
}

/// A frame with geometry and `expand`'s expansion done, ready for merging.
/// Each frame is made whole before the next, as a pipeline makes them: the
/// merge's timings depend on it (frames expanded later from copies merged
/// 1-2 ms slower per frame, paper terms included).
fn prepared(mut frame: Frame, expand: ExpandConfig) -> Result<Frame> {
    lidarflow::geometry::annotate(&mut frame, GeometryConfig::default());
    lidarflow::cluster::annotate(&mut frame, expand)?;
    Ok(frame)
}

/// `count` simulated frames spread over `seeds`, every fifth frame of each drive, expanded by `expand`.
pub fn sim_frames(seeds: &[u64], count: usize, labels: usize, expand: ExpandConfig) -> Result<Vec<Frame>> {
    let classes = ClassTable::default();
    let per_seed = count.div_ceil(seeds.len());
    let mut out = Vec::new();
    for &seed in seeds {
        let sim = Simulator::new(
            SimConfig {
                seed,
                frames: (per_seed * 5) as u64,
                labels: LabelCount::Count(labels),
                ..Default::default()
            },
            &classes,
        );
        for i in 0..per_seed {
            if out.len() < count {
                out.push(prepared(sim.frame(i as u64 * 5), expand)?);
            }
        }
    }
    Ok(out)
}

/// A sweep without its no-return points (exactly 0, 0, 0), with truth when labels are given, expanded by `expand`.
fn real_frame(bin: &Path, label: Option<&Path>, weak: usize, seed: u64, expand: ExpandConfig) -> Result<Frame> {
    let classes = ClassTable::default();
    let cloud = read_velodyne(bin)?;
    let truth = label
        .map(|l| read_semantic_labels(l, cloud.len(), &classes))
        .transpose()?;
    let (points, keep) = without_no_returns(&cloud);
    let mut frame = Frame::new(0, 0, "velo_link", points);
    if let Some((semantic, instance)) = truth {
        let semantic: Vec<u16> = keep.iter().map(|&i| semantic[i]).collect();
        let instance: Vec<u32> = keep.iter().map(|&i| instance[i]).collect();
        frame.weak_labels = sample_weak_labels(&semantic, weak, &mut Rng::new(seed, 7));
        frame.truth = Some(GroundTruth {
            semantic: Some(semantic),
            instance: Some(instance),
            ..Default::default()
        });
    }
    prepared(frame, expand)
}

/// The off-road frames of `sequences` under `root`, `weak` labels each, expanded by `expand`.
pub fn offroad_frames(root: &Path, sequences: &[&str], weak: usize, expand: ExpandConfig) -> Result<Vec<Frame>> {
    let mut out = Vec::new();
    for seq in sequences {
        let dir = root.join(seq).join("velodyne");
        let mut bins: Vec<PathBuf> = std::fs::read_dir(&dir)
            .map_err(|e| Error::file(&dir, e))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x == "bin"))
            .collect();
        bins.sort();
        for (k, bin) in bins.iter().enumerate() {
            let label = root
                .join(seq)
                .join("labels")
                .join(bin.file_stem().unwrap())
                .with_extension("label");
            out.push(real_frame(bin, Some(&label), weak, k as u64, expand)?);
        }
    }
    Ok(out)
}

/// The sequences found under the off-road root, sorted.
pub fn offroad_sequences(root: &Path) -> Result<Vec<String>> {
    let mut seqs: Vec<String> = std::fs::read_dir(root)
        .map_err(|e| Error::file(root, e))?
        .filter_map(|e| e.ok())
        .filter(|e| e.path().join("velodyne").is_dir())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    seqs.sort();
    Ok(seqs)
}

/// How one report row makes segments: the expansion before the merge, and the merge.
#[derive(Debug, Clone)]
struct Profile {
    /// The row's name.
    name: &'static str,
    /// Region expansion.
    expand: ExpandConfig,
    /// The merge.
    merge: MergeConfig,
}

/// Merge every frame (expansion done) with `config` and measure.
pub fn evaluate(frames: &[Frame], config: &MergeConfig) -> Result<Quality> {
    let classes = ClassTable::default();
    let mut q = Quality::default();
    let mut times = Vec::new();
    let mut truth_points = 0usize;
    let (mut cp, mut ip, mut cb, mut pb, mut ca, mut pa) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    let mut confusion = Confusion::new(classes.len());
    let mut clicks = vec![0u64; classes.len()];
    for f in frames {
        let mut f = f.clone();
        let before = f.annotations.pseudo_labels.clone().unwrap_or_default();
        let t = Instant::now();
        lidarflow::merge::annotate(&mut f, config, &classes)?;
        times.push(t.elapsed().as_secs_f64() * 1e3);
        let a = &f.annotations;
        let n = f.len();
        q.clusters += a.clusters.len() as f64 / frames.len() as f64;
        q.segments += a.segments.len() as f64 / frames.len() as f64;
        q.segment_size += n as f64 / a.segments.len().max(1) as f64 / frames.len() as f64;
        let Some(truth) = &f.truth else { continue };
        let (Some(semantic), Some(instance)) = (&truth.semantic, &truth.instance) else {
            continue;
        };
        // Unlabelled truth is left out of every figure, as `lidarflow eval` leaves it out.
        let pure = segment_purity(a.segment.as_ref().expect("merge sets segments"), semantic, instance);
        let scored = pure.points as f64;
        truth_points += pure.points;
        cp += pure.class * scored;
        ip += pure.instance * scored;
        let (c, p) = pseudo_label_quality(&before, semantic);
        cb += c * scored;
        pb += p * scored;
        let pseudo = a.pseudo_labels.as_ref().unwrap();
        let (c, p) = pseudo_label_quality(pseudo, semantic);
        ca += c * scored;
        pa += p * scored;
        confusion.add(semantic, pseudo, 0);
        for w in &f.weak_labels {
            if let Some(n) = clicks.get_mut(w.class as usize) {
                *n += 1;
            }
        }
    }
    let t = truth_points.max(1) as f64;
    Ok(Quality {
        class_purity: cp / t,
        instance_purity: ip / t,
        before: (cb / t, pb / t),
        after: (ca / t, pa / t),
        ms: median(times),
        pseudo_confusion: (truth_points > 0).then_some(confusion),
        clicks,
        ..q
    })
}

fn header() -> String {
    format!(
        "{:<30} {:>6} {:>9} {:>9} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>7}\n",
        "set", "labels", "clusters", "segments", "pts/seg", "class-p", "inst-p", "cov0", "cov", "prec", "ms"
    )
}

fn row(name: &str, labels: usize, q: &Quality) -> String {
    format!(
        "{:<30} {:>6} {:>9.0} {:>9.0} {:>8.1} {:>8.4} {:>8.4} {:>8.4} {:>8.4} {:>8.4} {:>7.2}\n",
        name,
        labels,
        q.clusters,
        q.segments,
        q.segment_size,
        q.class_purity,
        q.instance_purity,
        q.before.0,
        q.after.0,
        q.after.1,
        q.ms
    )
}

/// The pseudo labels of `q` class by class: share of the labelled truth,
/// clicks, recall (the class's points labelled with it) and precision (of the
/// points labelled with it, those whose truth is the class).
fn by_class_table(q: &Quality, classes: &ClassTable) -> String {
    let Some(m) = &q.pseudo_confusion else {
        return "no truth to score the pseudo labels against\n".into();
    };
    let points: u64 = m.counts.iter().skip(1).flatten().sum();
    let mut out = format!(
        "{:<16} {:>8} {:>7} {:>8} {:>9}\n",
        "class", "points", "clicks", "recall", "precision"
    );
    for id in 1..m.counts.len() {
        let Some(recall) = m.recall(id) else { continue };
        let name = classes
            .get(id as u16)
            .map_or_else(|| format!("id {id}"), |k| k.name.clone());
        out += &format!(
            "{name:<16} {:>7.2}% {:>7} {:>8.3} {:>9.3}\n",
            100.0 * m.counts[id].iter().sum::<u64>() as f64 / points.max(1) as f64,
            q.clicks[id],
            recall,
            m.precision(id).unwrap_or(0.0)
        );
    }
    out
}

/// The profiles every report compares: the paper's terms and ours after the
/// outdoor expansion, and the noisy profile for real sweeps.
fn profiles() -> [Profile; 3] {
    [
        Profile {
            name: "paper terms",
            expand: ExpandConfig::OUTDOOR,
            merge: MergeConfig::paper(),
        },
        Profile {
            name: "outdoor (ours)",
            expand: ExpandConfig::OUTDOOR,
            merge: MergeConfig::outdoor(),
        },
        Profile {
            name: "noisy (ours, real)",
            expand: ExpandConfig::NOISY,
            merge: MergeConfig::noisy(),
        },
    ]
}

/// How well each term alone tells apart adjacent clusters of one truth class
/// from those of two: the AUC, P(term of a same-class pair > term of a
/// different-class pair), over adjacencies whose clusters both hold 3+ points.
fn term_separation(frames: &[Frame], k: usize) -> String {
    let config = MergeConfig::outdoor();
    let (mut same, mut diff) = (vec![Vec::new(); Term::ALL.len()], vec![Vec::new(); Term::ALL.len()]);
    for f in frames {
        let a = &f.annotations;
        let (Some(cluster), Some(truth)) = (&a.cluster, f.truth.as_ref().and_then(|t| t.semantic.as_ref())) else {
            continue;
        };
        let graph = cluster_graph(
            a.knn.as_ref().unwrap(),
            k,
            cluster,
            a.clusters.len(),
            a.normals.as_ref().unwrap(),
            &f.points,
        );
        let mut votes = vec![std::collections::HashMap::<u16, u32>::new(); a.clusters.len()];
        for (&c, &t) in cluster.iter().zip(truth) {
            *votes[c as usize - 1].entry(t).or_default() += 1;
        }
        let majority: Vec<u16> = votes
            .iter()
            .map(|v| {
                v.iter()
                    .max_by_key(|&(c, n)| (*n, std::cmp::Reverse(*c)))
                    .map_or(0, |(c, _)| *c)
            })
            .collect();
        let extras = ClusterExtras::default();
        for e in &graph.edges {
            let (x, y) = (e.a as usize - 1, e.b as usize - 1);
            if a.clusters[x].size < 3 || a.clusters[y].size < 3 {
                continue;
            }
            let pair = Pair {
                edge: e,
                stats: (&a.clusters[x], &a.clusters[y]),
                extras: (&extras, &extras),
                cross: (graph.cross[x], graph.cross[y]),
                classes: None,
            };
            for (t, term) in Term::ALL.into_iter().enumerate() {
                let v = config.similarity.term(term, &pair);
                if majority[x] == majority[y] {
                    same[t].push(v)
                } else {
                    diff[t].push(v)
                }
            }
        }
    }
    let mut out =
        format!("term separation on the {k}-NN cluster graph (AUC: same-class pair above a different-class one)\n");
    for (t, term) in Term::ALL.into_iter().enumerate() {
        let mut d = diff[t].clone();
        d.sort_by(|a, b| a.total_cmp(b));
        let auc = if same[t].is_empty() || d.is_empty() {
            f64::NAN
        } else {
            same[t]
                .iter()
                .map(|&v| {
                    (d.partition_point(|&y| y < v) as f64
                        + d[d.partition_point(|&y| y < v)..]
                            .iter()
                            .take_while(|&&y| y == v)
                            .count() as f64
                            / 2.0)
                        / d.len() as f64
                })
                .sum::<f64>()
                / same[t].len() as f64
        };
        out += &format!(
            "  {:<11} AUC {auc:.3} ({} same-class, {} different-class pairs)\n",
            term.name(),
            same[t].len(),
            d.len()
        );
    }
    out
}

fn sweep(frames: &[Frame], labels: usize, name: &str, out: &mut String) -> Result<()> {
    let sets: [&[Term]; 6] = [
        &Term::PAPER,
        &[Term::Color, Term::Step],
        &[Term::Color, Term::Continuity, Term::Step],
        &[Term::Scale, Term::Iou],
        &[Term::Scale, Term::Iou, Term::Continuity],
        &Term::ALL,
    ];
    for terms in sets {
        for (merge, seed) in [(1.25, 1.5), (1.35, 1.5), (1.45, 1.55), (1.5, 1.7)] {
            for absorb in [0, 5, 10, 20] {
                let mut c = MergeConfig::outdoor();
                c.similarity.terms = terms.to_vec();
                c.thresholds = Thresholds {
                    merge,
                    seed,
                    absorb,
                    absorb_by: AbsorbRule::Edges,
                };
                let q = evaluate(frames, &c)?;
                let names: Vec<&str> = terms.iter().map(|t| t.name()).collect();
                let label = format!("{name} {} {merge}/{seed} a{absorb}", names.join("+"));
                out.push_str(&row(&label, labels, &q));
            }
        }
    }
    Ok(())
}

/// The noisy profile's sweep on the off-road tuning sequences: expansion
/// angles, the size under which fragments are absorbed and the rule that
/// absorbs them, with no merging by similarity.
fn noisy_sweep(root: &Path, out: &mut String) -> Result<()> {
    let rules = [
        ("edges", AbsorbRule::Edges, [10, 15, 20, 25, 30]),
        (
            "height",
            AbsorbRule::Height {
                normal_weight: HEIGHT_NORMAL_WEIGHT,
            },
            [20, 24, 26, 28, 30],
        ),
    ];
    for angle_deg in [1.0, 1.5, 2.2, 3.0, 5.0, 10.0, 15.0] {
        let expand = ExpandConfig {
            angle_deg,
            ..ExpandConfig::NOISY
        };
        let frames = offroad_frames(root, &OFFROAD_TUNING, 20, expand)?;
        for (name, rule, sizes) in rules {
            for absorb in sizes {
                let mut c = MergeConfig::noisy();
                c.thresholds.absorb = absorb;
                c.thresholds.absorb_by = rule;
                let q = evaluate(&frames, &c)?;
                out.push_str(&row(&format!("offroad noisy {angle_deg}° {name} a{absorb}"), 20, &q));
            }
        }
    }
    Ok(())
}

/// Every profile measured on frames from `make` with its expansion (made once
/// for consecutive profiles that share one).
fn profile_rows(mut make: impl FnMut(ExpandConfig) -> Result<Vec<Frame>>) -> Result<Vec<(Profile, Quality)>> {
    let mut frames: Option<(ExpandConfig, Vec<Frame>)> = None;
    let mut rows = Vec::new();
    for profile in profiles() {
        if frames.as_ref().is_none_or(|(expand, _)| *expand != profile.expand) {
            frames = Some((profile.expand, make(profile.expand)?));
        }
        let q = evaluate(&frames.as_ref().expect("made above").1, &profile.merge)?;
        rows.push((profile, q));
    }
    Ok(rows)
}

/// The report (or, with `tune`, the sweep on the tuning data).
pub fn run(b: &MergeBench) -> Result<String> {
    let mut out = String::new();
    if b.tune {
        out += &format!("merge --tune: seeds {TUNING_SEEDS:?}, off-road sequences {OFFROAD_TUNING:?}\n");
        let frames = sim_frames(&TUNING_SEEDS, b.frames, 20, ExpandConfig::OUTDOOR)?;
        out += &term_separation(&frames, 8);
        out += &term_separation(&frames, 16);
        out += &header();
        sweep(&frames, 20, "sim", &mut out)?;
        if let Some(root) = &b.offroad {
            let frames = offroad_frames(root, &OFFROAD_TUNING, 20, ExpandConfig::OUTDOOR)?;
            out += &term_separation(&frames, 8);
            sweep(&frames, 20, "offroad", &mut out)?;
            noisy_sweep(root, &mut out)?;
        }
        return Ok(out);
    }
    out += &format!(
        "merge: simulated seeds {REPORT_SEEDS:?} (tuned on {TUNING_SEEDS:?}), {} frames per row\n",
        b.frames
    );
    out += &header();
    let mut outdoor_by_class = Vec::new();
    for &labels in &b.labels {
        let rows = profile_rows(|expand| sim_frames(&REPORT_SEEDS, b.frames, labels, expand))?;
        for (profile, q) in rows {
            out += &row(&format!("sim, {}", profile.name), labels, &q);
            if profile.merge == MergeConfig::outdoor() {
                outdoor_by_class.push((labels, q));
            }
        }
    }
    let classes = ClassTable::default();
    for (labels, q) in &outdoor_by_class {
        out += &format!("\npseudo labels by class, sim, outdoor (ours), {labels} labels per frame\n");
        out += &by_class_table(q, &classes);
    }
    if let Some(root) = &b.offroad {
        let report: Vec<String> = offroad_sequences(root)?
            .into_iter()
            .filter(|s| !OFFROAD_TUNING.contains(&s.as_str()))
            .collect();
        let report: Vec<&str> = report.iter().map(String::as_str).collect();
        out += &format!("\noff-road sequences {report:?} (tuned on {OFFROAD_TUNING:?}), every frame\n");
        out += &header();
        for &labels in &b.labels {
            for (profile, q) in profile_rows(|expand| offroad_frames(root, &report, labels, expand))? {
                out += &row(&format!("offroad, {}", profile.name), labels, &q);
            }
        }
    }
    if !b.kitti.is_empty() {
        out += "\nKITTI sweeps (no truth: segments and ms only)\n";
        out += &header();
        for path in &b.kitti {
            let name = path
                .file_name()
                .map_or("kitti".into(), |n| n.to_string_lossy().into_owned());
            for (profile, q) in profile_rows(|expand| Ok(vec![real_frame(path, None, 0, 0, expand)?]))? {
                out += &row(&format!("{name}, {}", profile.name), 0, &q);
            }
        }
    }
    Ok(out)
}
