//! The network's labels voted over regions of the front end.
//!
//! The range network labels pixels, and a point takes its label from the
//! pixels near it, so labels fray where two surfaces meet in the image. The
//! expansion's clusters (and the merge's segments) are grouped by geometry
//! alone and are nearly pure. Voting within them gives every point of a
//! region the class its points' predictions favour, each point weighing by
//! its score. Two kinds of point keep their own label (measured in
//! docs/results.md): a point the network is sure of, since a cluster on flat
//! ground can run from the road onto the sidewalk where the network was
//! right at the kerb; and a point of a thing class, since a far car of a dozen
//! points can share a cluster with the road or a wall beside it, and voting
//! its points away loses the object.

/// The regions the network's labels are voted over.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RegionVote {
    /// Each point keeps its own label.
    #[default]
    None,
    /// The expansion's clusters (`cluster`).
    Clusters,
    /// The merge's segments (`segment`).
    Segments,
}

impl RegionVote {
    /// The choice named `name`, as in the `segment` operator's `region_vote` parameter.
    pub fn named(name: &str) -> Option<Self> {
        match name {
            "none" => Some(Self::None),
            "clusters" => Some(Self::Clusters),
            "segments" => Some(Self::Segments),
            _ => None,
        }
    }
}

/// When a region's vote overrides a point's own label.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VoteRule {
    /// The winning class's least share of the region's summed score.
    pub min_share: f32,
    /// A point whose own score reaches this keeps its label (above 1: none does).
    pub keep_score: f32,
}

impl Default for VoteRule {
    /// The `segment` operator's defaults, chosen on simulated seeds 100-101.
    fn default() -> Self {
        Self {
            min_share: 0.5,
            keep_score: 0.9,
        }
    }
}

/// Give every point of each region (`region[i]`, ids from 1; 0 = in none, left
/// alone) the class with the largest sum of scores among the region's points,
/// and as its score that sum over the region's size. A region whose winning
/// class holds less than `rule.min_share` of the region's summed score keeps
/// its points' own labels; so does every point scored `rule.keep_score` or
/// more, and every point whose own class `keeps`. Kept points still vote.
pub fn vote_over_regions(
    semantic: &mut [u16],
    score: &mut [f32],
    region: &[u32],
    rule: VoteRule,
    keeps: impl Fn(u16) -> bool,
) {
    assert!(
        semantic.len() == score.len() && semantic.len() == region.len(),
        "one label, score and region per point"
    );
    let regions = region.iter().copied().max().unwrap_or(0) as usize;
    let classes = semantic.iter().copied().max().map_or(0, |c| c as usize + 1);
    if regions == 0 || classes == 0 {
        return;
    }
    // Summed score per (region, class), and points per region.
    let mut sums = vec![0f32; (regions + 1) * classes];
    let mut sizes = vec![0u32; regions + 1];
    for ((&r, &c), &s) in region.iter().zip(semantic.iter()).zip(score.iter()) {
        sums[r as usize * classes + c as usize] += s;
        sizes[r as usize] += 1;
    }
    // The winner of each region, with its score; `None` keeps the points' own.
    let winners: Vec<Option<(u16, f32)>> = (0..=regions)
        .map(|r| {
            let row = &sums[r * classes..(r + 1) * classes];
            let total: f32 = row.iter().sum();
            let (class, &best) = row.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1))?;
            (r > 0 && total > 0.0 && best >= rule.min_share * total).then(|| (class as u16, best / sizes[r] as f32))
        })
        .collect();
    for ((&r, c), s) in region.iter().zip(semantic.iter_mut()).zip(score.iter_mut()) {
        if let Some((class, mean)) = winners[r as usize].filter(|_| *s < rule.keep_score && !keeps(*c)) {
            *c = class;
            *s = mean;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every region voted, no point kept for its score.
    const ALWAYS: VoteRule = VoteRule {
        min_share: 0.0,
        keep_score: 2.0,
    };

    #[test]
    fn a_point_of_a_kept_class_keeps_it_and_still_votes() {
        // Region 1: class 3 at 0.9 + 0.8 against class 1 at 0.7 + 0.6 + 0.6 = 1.9:
        // class 1 wins, and the kept class 3 stays on its own points.
        let mut semantic = vec![3, 3, 1, 1, 1];
        let mut score = vec![0.9, 0.8, 0.7, 0.6, 0.6];
        vote_over_regions(&mut semantic, &mut score, &[1; 5], ALWAYS, |c| c == 3);
        assert_eq!(semantic, vec![3, 3, 1, 1, 1]);
        assert_eq!(&score[..2], &[0.9, 0.8]);
        assert!((score[2] - 1.9 / 5.0).abs() < 1e-6, "{score:?}");
    }

    #[test]
    fn each_region_takes_its_points_heaviest_class() {
        // Region 1: class 3 twice (0.9 + 0.8 = 1.7) against class 5 once (0.95).
        // Region 2: class 5 at 0.6 against class 3 at 0.5. Point 5 is in no region.
        let mut semantic = vec![3, 3, 5, 5, 3, 7];
        let mut score = vec![0.9, 0.8, 0.95, 0.6, 0.5, 0.4];
        let region = vec![1, 1, 1, 2, 2, 0];
        vote_over_regions(&mut semantic, &mut score, &region, ALWAYS, |_| false);
        assert_eq!(semantic, vec![3, 3, 3, 5, 5, 7]);
        let expected = [1.7 / 3.0, 1.7 / 3.0, 1.7 / 3.0, 0.3, 0.3, 0.4];
        for (s, e) in score.iter().zip(expected) {
            assert!((s - e).abs() < 1e-6, "{score:?}");
        }
    }

    #[test]
    fn a_point_the_network_is_sure_of_keeps_its_label() {
        // Region 1's class 3 wins (1.7 against 0.95), but the point scored 0.95 keeps class 5.
        let mut semantic = vec![3, 3, 5];
        let mut score = vec![0.9, 0.8, 0.95];
        let rule = VoteRule {
            keep_score: 0.9,
            ..ALWAYS
        };
        vote_over_regions(&mut semantic, &mut score, &[1; 3], rule, |_| false);
        assert_eq!(semantic, vec![3, 3, 5]);
        assert_eq!([score[0], score[2]], [0.9, 0.95]);
        assert!((score[1] - 1.7 / 3.0).abs() < 1e-6, "{score:?}");
    }

    #[test]
    fn a_region_without_a_clear_winner_keeps_its_labels() {
        // Region 1's winner holds 1.7 / 2.65 = 0.64 of its score; region 2's 0.6 / 1.1 = 0.55.
        let mut semantic = vec![3, 3, 5, 5, 3];
        let mut score = vec![0.9, 0.8, 0.95, 0.6, 0.5];
        let region = vec![1, 1, 1, 2, 2];
        let rule = VoteRule {
            min_share: 0.6,
            ..ALWAYS
        };
        vote_over_regions(&mut semantic, &mut score, &region, rule, |_| false);
        assert_eq!(semantic, vec![3, 3, 3, 5, 3]);
        assert_eq!(&score[3..], &[0.6, 0.5]);
    }
}
