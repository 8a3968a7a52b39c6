//! How alike two adjacent clusters are: terms in [0, 1] and the score
//! S = 2·[(1 − a)·mean(geometric terms) + a·M_seg] in [0, 2] (DESIGN §4), so
//! the paper's thresholds (1.25 merge, 1.5 seed) keep their meaning.
//!
//! The paper's geometric terms are M_color, M_scale and M_iou. Three more come
//! from the cluster graph and are switched on where they earn their place by
//! measurement (`lidarflow bench merge` reports both sets): boundary strength,
//! normal continuity across the boundary, and the step between the surfaces.

use super::graph::ClusterEdge;
use crate::frame::ClusterStats;

/// One term of the similarity.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Term {
    /// Mean intensity (and colour, when the cloud has it): 1 − relative difference.
    Color,
    /// Extent ratio: smaller over larger principal size.
    Scale,
    /// IoU of the two bounding boxes, each dilated by [`SimilarityConfig::dilation`].
    Iou,
    /// Joining k-NN edges over the cross edges of the cluster with fewer.
    Boundary,
    /// Normal agreement across the boundary: mean |cos| mapped so 45° and beyond score 0.
    Continuity,
    /// Distance of the neighbours from each other's tangent planes: exp(−offset / step_scale).
    Step,
}

impl Term {
    /// Every term, in the order `terms` lists them.
    pub const ALL: [Term; 6] = [
        Term::Color,
        Term::Scale,
        Term::Iou,
        Term::Boundary,
        Term::Continuity,
        Term::Step,
    ];

    /// The paper's three geometric terms.
    pub const PAPER: [Term; 3] = [Term::Color, Term::Scale, Term::Iou];

    /// Its name in pipeline files.
    pub fn name(self) -> &'static str {
        match self {
            Term::Color => "color",
            Term::Scale => "scale",
            Term::Iou => "iou",
            Term::Boundary => "boundary",
            Term::Continuity => "continuity",
            Term::Step => "step",
        }
    }

    /// The term called `name`.
    pub fn from_name(name: &str) -> Option<Term> {
        Term::ALL.into_iter().find(|t| t.name() == name)
    }
}

/// How the geometric terms make one value.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Combine {
    /// Their arithmetic mean (the design's): a high term makes up for a low one.
    Mean,
    /// Their geometric mean: any one term near 0 vetoes the merge.
    Geometric,
}

/// Parameters of the similarity.
#[derive(Debug, Clone, PartialEq)]
pub struct SimilarityConfig {
    /// The geometric terms.
    pub terms: Vec<Term>,
    /// How they are averaged.
    pub combine: Combine,
    /// Weight of the semantic term, `a` (0 while there are no class distributions).
    pub semantic_weight: f32,
    /// Metres each box grows by on every side before the IoU.
    pub dilation: f32,
    /// Metres of tangent-plane offset at which [`Term::Step`] falls to 1/e.
    pub step_scale: f32,
}

/// What one cluster brings to the similarity besides its statistics.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ClusterExtras {
    /// Mean colour (0..255 per channel), when the cloud has colour.
    pub rgb: Option<[f32; 3]>,
}

/// 1 − |a − b| / max(a, b): scale-free, so 0..1 and 0..255 intensities behave alike.
fn relative_agreement(a: f32, b: f32) -> f32 {
    let m = a.abs().max(b.abs());
    if m <= f32::EPSILON {
        1.0
    } else {
        (1.0 - (a - b).abs() / m).clamp(0.0, 1.0)
    }
}

/// How a cluster or a whole segment looks.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Appearance {
    /// Mean intensity.
    pub intensity: f32,
    /// Mean colour (0..255 per channel), when the cloud has colour.
    pub rgb: Option<[f32; 3]>,
}

impl Appearance {
    /// The appearance of a cluster.
    pub fn of(stats: &ClusterStats, extras: &ClusterExtras) -> Self {
        Self {
            intensity: stats.mean_intensity,
            rgb: extras.rgb,
        }
    }
}

/// M_color: intensity agreement, averaged with colour agreement when both have colour.
pub fn color_term(a: &ClusterStats, b: &ClusterStats, ea: &ClusterExtras, eb: &ClusterExtras) -> f32 {
    appearance_agreement(Appearance::of(a, ea), Appearance::of(b, eb))
}

/// Agreement of two appearances in [0, 1]: 1 − relative intensity difference,
/// averaged with 1 − colour distance / (255·√3) when both have colour.
pub fn appearance_agreement(a: Appearance, b: Appearance) -> f32 {
    let intensity = relative_agreement(a.intensity, b.intensity);
    match (a.rgb, b.rgb) {
        (Some(ca), Some(cb)) => {
            let d = ((ca[0] - cb[0]).powi(2) + (ca[1] - cb[1]).powi(2) + (ca[2] - cb[2]).powi(2)).sqrt();
            (intensity + (1.0 - d / (255.0 * 3f32.sqrt())).clamp(0.0, 1.0)) / 2.0
        }
        _ => intensity,
    }
}

/// M_scale: the smaller principal size over the larger (sizes from the PCA spreads, 1 cm floor).
pub fn scale_term(a: &ClusterStats, b: &ClusterStats) -> f32 {
    let size = |s: &ClusterStats| {
        let [x, y, z] = s.principal_sd;
        (x * x + y * y + z * z).sqrt().max(0.01)
    };
    let (sa, sb) = (size(a), size(b));
    sa.min(sb) / sa.max(sb)
}

/// M_iou: IoU of the axis-aligned boxes, each grown by `dilation` on every side.
pub fn iou_term(a: &ClusterStats, b: &ClusterStats, dilation: f32) -> f32 {
    let mut inter = 1.0f32;
    let (mut va, mut vb) = (1.0f32, 1.0f32);
    for k in 0..3 {
        let (lo_a, hi_a) = (a.min[k] - dilation, a.max[k] + dilation);
        let (lo_b, hi_b) = (b.min[k] - dilation, b.max[k] + dilation);
        inter *= (hi_a.min(hi_b) - lo_a.max(lo_b)).max(0.0);
        va *= hi_a - lo_a;
        vb *= hi_b - lo_b;
    }
    let union = va + vb - inter;
    if union <= 0.0 {
        0.0
    } else {
        (inter / union).clamp(0.0, 1.0)
    }
}

/// Boundary strength: the joining edges over the cross edges of the cluster that has fewer.
pub fn boundary_term(edge: &ClusterEdge, cross_a: u32, cross_b: u32) -> f32 {
    let fewer = cross_a.min(cross_b).max(1);
    (edge.edges as f32 / fewer as f32).min(1.0)
}

/// Normal continuity: mean |cos| across the boundary, 1 when parallel, 0 from 45° on.
pub fn continuity_term(edge: &ClusterEdge) -> f32 {
    let floor = std::f32::consts::FRAC_1_SQRT_2;
    ((edge.mean_cos - floor) / (1.0 - floor)).clamp(0.0, 1.0)
}

/// Surface step: exp(−mean tangent-plane offset / `scale`).
pub fn step_term(edge: &ClusterEdge, scale: f32) -> f32 {
    (-edge.mean_offset / scale.max(1e-6)).exp()
}

/// M_seg: 1 − JS(p, q) / ln 2 of two class distributions (each summing to 1), in [0, 1].
pub fn seg_term(p: &[f32], q: &[f32]) -> f32 {
    let kl_to_mean = |x: &[f32]| -> f64 {
        x.iter()
            .zip(p.iter().zip(q))
            .filter(|(&xi, _)| xi > 0.0)
            .map(|(&xi, (&pi, &qi))| {
                let m = 0.5 * (pi as f64 + qi as f64);
                xi as f64 * (xi as f64 / m).ln()
            })
            .sum()
    };
    let js = 0.5 * kl_to_mean(p) + 0.5 * kl_to_mean(q);
    (1.0 - js / std::f64::consts::LN_2).clamp(0.0, 1.0) as f32
}

/// Everything the score of one adjacency reads.
#[derive(Debug, Clone, Copy)]
pub struct Pair<'a> {
    /// The adjacency.
    pub edge: &'a ClusterEdge,
    /// Statistics of its two clusters.
    pub stats: (&'a ClusterStats, &'a ClusterStats),
    /// Their extras.
    pub extras: (&'a ClusterExtras, &'a ClusterExtras),
    /// Their cross-edge counts.
    pub cross: (u32, u32),
    /// Their class distributions, when a network has given them.
    pub classes: Option<(&'a [f32], &'a [f32])>,
}

impl SimilarityConfig {
    /// One geometric term of `pair`.
    pub fn term(&self, term: Term, pair: &Pair<'_>) -> f32 {
        let (a, b) = pair.stats;
        match term {
            Term::Color => color_term(a, b, pair.extras.0, pair.extras.1),
            Term::Scale => scale_term(a, b),
            Term::Iou => iou_term(a, b, self.dilation),
            Term::Boundary => boundary_term(pair.edge, pair.cross.0, pair.cross.1),
            Term::Continuity => continuity_term(pair.edge),
            Term::Step => step_term(pair.edge, self.step_scale),
        }
    }

    /// The geometric terms, each valued by `value`, combined into one value in [0, 1].
    pub fn combine(&self, value: impl Fn(Term) -> f32) -> f32 {
        if self.terms.is_empty() {
            return 0.0;
        }
        let n = self.terms.len() as f32;
        let values = self.terms.iter().map(|&t| value(t));
        match self.combine {
            Combine::Mean => values.sum::<f32>() / n,
            Combine::Geometric => (values.map(|v| v.max(1e-6).ln()).sum::<f32>() / n).exp(),
        }
    }

    /// S = 2·[(1 − a)·mean(geometric terms) + a·M_seg]; without class distributions a = 0.
    pub fn score(&self, pair: &Pair<'_>) -> f32 {
        self.score_with(pair, |t| self.term(t, pair))
    }

    /// S as [`SimilarityConfig::score`], the geometric terms valued by `value`
    /// (the merge values M_color against the growing segment's appearance).
    pub fn score_with(&self, pair: &Pair<'_>, value: impl Fn(Term) -> f32) -> f32 {
        let geometric = self.combine(value);
        match pair.classes {
            Some((p, q)) if self.semantic_weight > 0.0 => {
                let a = self.semantic_weight;
                2.0 * ((1.0 - a) * geometric + a * seg_term(p, q))
            }
            _ => 2.0 * geometric,
        }
    }
}
