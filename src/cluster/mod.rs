//! Clustering: region expansion over the frame's neighbour graph (the paper's
//! Algorithm 1), the pseudo labels it yields, and per-cluster statistics for
//! the merge stage ([`annotate`]; the `expand` operator runs it in a pipeline).

mod expand;
mod stats;

pub use expand::{expand, ExpandConfig, Expansion};
pub use stats::cluster_stats;

use crate::error::{Error, Result};
use crate::frame::Frame;

/// Run region expansion on a frame that has been through the geometry stage.
pub fn annotate(frame: &mut Frame, config: ExpandConfig) -> Result<()> {
    let a = &frame.annotations;
    let (Some(graph), Some(normals), Some(curvature)) = (&a.knn, &a.normals, &a.curvature) else {
        return Err(Error::msg(
            "region expansion needs the neighbour graph, normals and curvature: put a `geometry` node before `expand`",
        ));
    };
    let flags = a.surface_flags.as_deref();
    let e = expand(graph, normals, curvature, flags, &frame.weak_labels, config);
    let stats = cluster_stats(&frame.points, normals, &e.cluster, &e.labels);
    let a = &mut frame.annotations;
    if a.semantic.is_none() {
        // Until a network stage predicts classes, the pseudo labels are the best labels there are.
        a.semantic = Some(e.pseudo_labels.clone());
    }
    a.pseudo_labels = Some(e.pseudo_labels);
    a.cluster = Some(e.cluster);
    a.clusters = stats;
    Ok(())
}
