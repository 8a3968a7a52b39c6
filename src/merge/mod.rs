//! Merging region-expansion clusters into segments (paper §III-B, DESIGN §4),
//! so that each click labels a whole surface or object.
//!
//! [`cluster_graph`] finds which clusters touch, [`SimilarityConfig::score`]
//! scores each adjacency, [`grow`] grows segments over the graph as
//! Algorithm 1 does over points, and [`annotate`] writes the segments, their
//! statistics, the pseudo labels they spread and the instance candidates into
//! a frame that has been through `geometry` and `expand`.

mod graph;
mod grow;
mod similarity;

pub use graph::{cluster_graph, ClusterEdge, ClusterGraph};
pub use grow::{grow, AbsorbRule, Segmentation, Thresholds};
pub use similarity::{
    appearance_agreement, boundary_term, color_term, continuity_term, iou_term, scale_term, seg_term, step_term,
    Appearance, ClusterExtras, Combine, Pair, SimilarityConfig, Term,
};

use crate::cluster::cluster_stats;
use crate::error::{Error, Result};
use crate::frame::{ClassTable, Frame, PointCloud};

/// Metres of height step that a right angle between two clusters' normals
/// counts as in [`AbsorbRule::Height`], as the noisy profile sets it (chosen on
/// the off-road tuning sequences: 0.05-0.2 within 0.0005 purity of each other,
/// 0 and 0.4 lower).
pub const HEIGHT_NORMAL_WEIGHT: f32 = 0.1;

/// Settings of the merge stage.
#[derive(Debug, Clone, PartialEq)]
pub struct MergeConfig {
    /// The similarity's terms and weights.
    pub similarity: SimilarityConfig,
    /// Condition 3 and 4 thresholds.
    pub thresholds: Thresholds,
    /// Neighbours per point that make the cluster graph (at most the k-NN graph's).
    pub k: usize,
}

impl MergeConfig {
    /// The paper as written: its three geometric terms, thresholds 1.25 and 1.5,
    /// boxes dilated by 10 cm.
    pub fn paper() -> Self {
        Self {
            similarity: SimilarityConfig {
                terms: Term::PAPER.to_vec(),
                combine: Combine::Mean,
                semantic_weight: 0.0,
                dilation: 0.1,
                step_scale: 0.05,
            },
            thresholds: Thresholds {
                merge: 1.25,
                seed: 1.5,
                absorb: 0,
                absorb_by: AbsorbRule::Edges,
            },
            k: 16,
        }
    }

    /// Indoor scenes (dense RGB-D or indoor LiDAR): the paper's settings.
    pub fn indoor() -> Self {
        Self::paper()
    }

    /// No merging: every expansion cluster is its own segment and its weak
    /// label, if any, its pseudo label (training's ablation without the merge).
    pub fn none() -> Self {
        Self {
            thresholds: Thresholds {
                merge: f32::INFINITY,
                seed: f32::INFINITY,
                absorb: 0,
                absorb_by: AbsorbRule::Edges,
            },
            ..Self::outdoor()
        }
    }

    /// Real sweeps whose normals are noisy (with `expand`'s noisy profile),
    /// tuned on the real off-road sensor's sequences 01-03 (`lidarflow bench
    /// merge --tune`): no merging by similarity, since no term separates
    /// classes there well enough to merge at purity 0.95 (the best, M_scale,
    /// AUC 0.74; colour and step 0.50 and 0.47), and every segment under 28
    /// points absorbed along the smallest height steps
    /// ([`AbsorbRule::Height`], [`HEIGHT_NORMAL_WEIGHT`]). The choice: the
    /// largest segments on the tuning sequences at class purity ≥ 0.955 (the
    /// goal's 0.95 plus the 0.005 by which the sequences reported on fell
    /// short of the tuning ones before) and pseudo-label precision ≥ 0.95:
    /// purity 0.955 at 70 points per segment, precision 0.960. The edge-count
    /// rule reached 0.955 at 61 points.
    pub fn noisy() -> Self {
        Self {
            thresholds: Thresholds {
                merge: f32::INFINITY,
                seed: f32::INFINITY,
                absorb: 28,
                absorb_by: AbsorbRule::Height {
                    normal_weight: HEIGHT_NORMAL_WEIGHT,
                },
            },
            ..Self::outdoor()
        }
    }

    /// Outdoor LiDAR, tuned on simulated HDL-64E frames of seeds 100 and 101
    /// against their truth (`lidarflow bench merge --tune`; docs/results.md):
    /// M_color and the surface step, on the 8 nearest neighbours, thresholds
    /// 1.5 / 1.7: the most coverage at pseudo-label precision ≥ 0.97 on the
    /// tuning seeds (a margin over the 0.95 goal); segments under 5 points join
    /// the neighbour they touch most (67 → 220 points per segment there, class
    /// purity 0.964 → 0.961, precision unchanged). Of the measured terms,
    /// boundary strength does not separate same-class from other-class
    /// neighbours (AUC 0.47) and M_scale barely (0.57); M_iou separates (0.81)
    /// but, being small for any small cluster beside a large one, holds
    /// coverage down; the 16-neighbour graph reaches across curbs and costs
    /// precision. On the real off-road sensor colour and step carry no signal
    /// (AUC 0.50 and 0.47; its intensity saturates): see docs/results.md.
    pub fn outdoor() -> Self {
        Self {
            similarity: SimilarityConfig {
                terms: vec![Term::Color, Term::Step],
                combine: Combine::Mean,
                semantic_weight: 0.0,
                dilation: 0.1,
                step_scale: 0.05,
            },
            thresholds: Thresholds {
                merge: 1.5,
                seed: 1.7,
                absorb: 5,
                absorb_by: AbsorbRule::Edges,
            },
            k: 8,
        }
    }
}

/// Mean colour of each cluster, when the cloud has colour.
fn cluster_colours(points: &PointCloud, cluster: &[u32], clusters: usize) -> Vec<ClusterExtras> {
    let Some(rgba) = &points.rgba else {
        return vec![ClusterExtras::default(); clusters];
    };
    let mut sums = vec![([0f64; 3], 0u32); clusters];
    for (&c, &v) in cluster.iter().zip(rgba) {
        let s = &mut sums[c as usize - 1];
        for (k, shift) in [24, 16, 8].into_iter().enumerate() {
            s.0[k] += ((v >> shift) & 0xff) as f64;
        }
        s.1 += 1;
    }
    sums.iter()
        .map(|(rgb, n)| ClusterExtras {
            rgb: (*n > 0).then(|| rgb.map(|c| (c / *n as f64) as f32)),
        })
        .collect()
}

/// What the growing reads of a frame that has been through `geometry` and
/// `expand`: the cluster graph, statistics and colours. Kept by the trainer,
/// which grows the same clusters again as its cluster network improves.
#[derive(Debug, Clone)]
pub struct MergeInputs {
    /// The cluster adjacency.
    pub graph: ClusterGraph,
    /// Statistics of each cluster (`stats[id - 1]`), weak label included.
    pub stats: Vec<crate::frame::ClusterStats>,
    /// Mean colour of each cluster.
    pub extras: Vec<ClusterExtras>,
}

impl MergeInputs {
    /// Read the graph, statistics and colours off `frame`.
    pub fn of_frame(frame: &Frame, config: &MergeConfig) -> Result<Self> {
        let a = &frame.annotations;
        let (Some(knn), Some(normals), Some(cluster)) = (&a.knn, &a.normals, &a.cluster) else {
            return Err(Error::msg(
                "merging needs the neighbour graph, normals and clusters: put `geometry` and `expand` nodes before `merge`",
            ));
        };
        let clusters = a.clusters.len();
        if cluster.iter().any(|&c| c == 0 || c as usize > clusters) {
            return Err(Error::msg(format!(
                "merging: cluster ids must lie in 1..={clusters} (the expansion's statistics)"
            )));
        }
        Ok(Self {
            graph: cluster_graph(knn, config.k, cluster, clusters, normals, &frame.points),
            stats: a.clusters.clone(),
            extras: cluster_colours(&frame.points, cluster, clusters),
        })
    }

    /// Grow segments; `classes[id - 1]` are the cluster class distributions M_seg reads, if any.
    pub fn grow(&self, config: &MergeConfig, classes: Option<&[Vec<f32>]>) -> Segmentation {
        grow(
            &self.graph,
            &self.stats,
            &self.extras,
            classes,
            &config.similarity,
            config.thresholds,
        )
    }
}

/// Merge the clusters of a frame: see the module docs. Fills
/// `annotations.segment`, `segments`, `pseudo_labels` (the segment's weak label,
/// 0 where none), `semantic` while it still holds the expansion's pseudo labels,
/// and `instance` (segments of thing classes, ids unique in the frame, 0 elsewhere).
pub fn annotate(frame: &mut Frame, config: &MergeConfig, classes: &ClassTable) -> Result<()> {
    let segmentation = MergeInputs::of_frame(frame, config)?.grow(config, None);
    apply(frame, &segmentation, classes);
    Ok(())
}

/// Write a segmentation of the frame's clusters into the frame (as [`annotate`]).
pub fn apply(frame: &mut Frame, segmentation: &Segmentation, classes: &ClassTable) {
    let a = &frame.annotations;
    let (Some(normals), Some(cluster)) = (&a.normals, &a.cluster) else {
        return;
    };
    let segment: Vec<u32> = cluster
        .iter()
        .map(|&c| segmentation.of_cluster[c as usize - 1])
        .collect();
    let segments = cluster_stats(&frame.points, normals, &segment, &segmentation.labels);
    let pseudo: Vec<u16> = segment.iter().map(|&s| segmentation.labels[s as usize - 1]).collect();
    // Instance candidates: segments whose class (their weak label) is a thing class.
    let mut instance_of_segment = vec![0u32; segmentation.segments()];
    let mut next = 0;
    for (s, &label) in segmentation.labels.iter().enumerate() {
        if classes.is_thing(label) {
            next += 1;
            instance_of_segment[s] = next;
        }
    }
    let instance: Vec<u32> = segment.iter().map(|&s| instance_of_segment[s as usize - 1]).collect();
    let a = &mut frame.annotations;
    if a.semantic.is_none() || a.semantic == a.pseudo_labels {
        // Until a network stage predicts classes, the pseudo labels are the best labels there are.
        a.semantic = Some(pseudo.clone());
    }
    a.pseudo_labels = Some(pseudo);
    a.segment = Some(segment);
    a.segments = segments;
    a.instance = Some(instance);
}
