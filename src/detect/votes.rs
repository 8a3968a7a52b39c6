//! Learned boxes from the detection head's per-point votes (VoteNet-style
//! proposals): the points the head calls object and the network calls a thing
//! class, grouped where their votes for the object's centre fall together,
//! each group boxed by its votes' mean centre, size and yaw.

use rustc_hash::FxHashMap;

use super::cells::cell_index;
use crate::frame::{Box3, ObjectVote};

/// A learned box and the points whose votes made it.
#[derive(Debug, Clone, PartialEq)]
pub struct VoteGroup {
    /// The box the votes agree on.
    pub boxed: Box3,
    /// The voters: indices of the cloud's points.
    pub voters: Vec<u32>,
}

/// Settings of [`group_votes`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VoteGrouping {
    /// Points whose objectness is below this do not vote.
    pub objectness: f32,
    /// Votes whose centres lie within this bird's-eye distance, metres, of a
    /// group's seed join the group.
    pub radius: f32,
    /// Votes a group needs to become a box. Default 5, as the instances'
    /// `min_points`: on the tuning seeds 100-101 it found more far cars than
    /// 10 did (learned recall 0.634 against 0.592) at the same AP.
    pub min_votes: usize,
}

impl Default for VoteGrouping {
    fn default() -> Self {
        Self {
            objectness: 0.5,
            radius: 1.0,
            min_votes: 5,
        }
    }
}

/// Boxes from `votes` (one per point) and the network's class per point
/// (`semantic`). Voters are the points of a thing class at or above the
/// objectness threshold; the most confident unassigned voter seeds a group
/// and takes every unassigned voter whose centre is within the radius. A box
/// takes its group's mean centre, the geometric mean of its sizes, the mean
/// of its yaws (on the doubled angle, as a box is the same turned by π), its
/// majority class, and as score the mean objectness times that class's share.
/// Boxes are not thinned here; `detect` runs NMS over them (and may refit
/// each to its voters' points first).
pub fn group_votes(
    votes: &[ObjectVote],
    semantic: &[u16],
    is_thing: impl Fn(u16) -> bool,
    config: &VoteGrouping,
) -> Vec<VoteGroup> {
    let mut voters: Vec<u32> = (0..votes.len().min(semantic.len()) as u32)
        .filter(|&i| votes[i as usize].objectness >= config.objectness && is_thing(semantic[i as usize]))
        .collect();
    voters.sort_by(|&a, &b| {
        votes[b as usize]
            .objectness
            .total_cmp(&votes[a as usize].objectness)
            .then(a.cmp(&b))
    });
    let radius = config.radius.max(1e-3);
    let cell = |c: [f32; 3]| (cell_index(c[0], radius), cell_index(c[1], radius));
    // Voters by the cell of their centre, in confidence order within a cell.
    let mut grid: FxHashMap<(i32, i32), Vec<usize>> = FxHashMap::default();
    for (rank, &i) in voters.iter().enumerate() {
        grid.entry(cell(votes[i as usize].center)).or_default().push(rank);
    }
    let mut taken = vec![false; voters.len()];
    let mut groups = Vec::new();
    for seed_rank in 0..voters.len() {
        if taken[seed_rank] {
            continue;
        }
        let seed = votes[voters[seed_rank] as usize].center;
        let (sx, sy) = cell(seed);
        let mut group = Vec::new();
        for dx in -1..=1 {
            for dy in -1..=1 {
                for &rank in grid.get(&(sx + dx, sy + dy)).into_iter().flatten() {
                    let c = votes[voters[rank] as usize].center;
                    if !taken[rank] && (c[0] - seed[0]).hypot(c[1] - seed[1]) <= radius {
                        taken[rank] = true;
                        group.push(voters[rank]);
                    }
                }
            }
        }
        if group.len() >= config.min_votes.max(1) {
            group.sort_unstable();
            groups.push(VoteGroup {
                boxed: box_of_group(&group, votes, semantic),
                voters: group,
            });
        }
    }
    groups
}

/// The box a group of voters agrees on.
fn box_of_group(group: &[u32], votes: &[ObjectVote], semantic: &[u16]) -> Box3 {
    let n = group.len() as f32;
    let (mut center, mut log_size) = ([0f32; 3], [0f32; 3]);
    let (mut cos2, mut sin2, mut objectness) = (0f32, 0f32, 0f32);
    let mut classes: FxHashMap<u16, usize> = FxHashMap::default();
    for &i in group {
        let i = i as usize;
        let v = &votes[i];
        for k in 0..3 {
            center[k] += v.center[k] / n;
            log_size[k] += v.size[k].max(1e-3).ln() / n;
        }
        cos2 += (2.0 * v.yaw).cos();
        sin2 += (2.0 * v.yaw).sin();
        objectness += v.objectness / n;
        *classes.entry(semantic[i]).or_default() += 1;
    }
    let (class, count) = classes
        .into_iter()
        .max_by(|a, b| a.1.cmp(&b.1).then(b.0.cmp(&a.0)))
        .expect("a group has a voter");
    Box3 {
        center,
        size: log_size.map(f32::exp),
        yaw: 0.5 * sin2.atan2(cos2),
        class,
        score: objectness * count as f32 / n,
        instance: 0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CAR: u16 = 1;
    const ROAD: u16 = 9;

    fn vote(objectness: f32, center: [f32; 3], yaw: f32) -> ObjectVote {
        ObjectVote {
            objectness,
            center,
            size: [4.0, 2.0, 1.5],
            yaw,
        }
    }

    #[test]
    fn two_clouds_of_votes_make_two_boxes_and_the_rest_none() {
        let mut votes = Vec::new();
        let mut semantic = Vec::new();
        // Object A around (10, 0), yaws 0.1 and π − 0.1 (the same box turned by π; mean 0).
        for k in 0..12 {
            let d = 0.05 * (k % 3) as f32;
            let yaw = if k % 2 == 0 { 0.1 } else { std::f32::consts::PI - 0.1 };
            votes.push(vote(0.9, [10.0 + d, -d, 0.8], yaw));
            semantic.push(CAR);
        }
        // Object B around (10, 5): 2.5 m beyond the radius.
        for _ in 0..11 {
            votes.push(vote(0.8, [10.0, 5.0, 0.8], 0.5));
            semantic.push(CAR);
        }
        // Too few votes, too unsure, or not a thing: no box.
        for _ in 0..4 {
            votes.push(vote(0.9, [30.0, 0.0, 0.8], 0.0));
            semantic.push(CAR);
        }
        for _ in 0..20 {
            votes.push(vote(0.3, [40.0, 0.0, 0.8], 0.0));
            semantic.push(CAR);
            votes.push(vote(0.9, [50.0, 0.0, 0.8], 0.0));
            semantic.push(ROAD);
        }
        let groups = group_votes(&votes, &semantic, |c| c == CAR, &VoteGrouping::default());
        assert_eq!(groups.len(), 2, "{groups:?}");
        assert_eq!(groups[0].voters, (0..12).collect::<Vec<u32>>());
        assert_eq!(groups[1].voters, (12..23).collect::<Vec<u32>>());
        let (a, b) = (&groups[0].boxed, &groups[1].boxed);
        assert!(
            (a.center[0] - 10.05).abs() < 1e-4 && (a.center[1] + 0.05).abs() < 1e-4,
            "{a:?}"
        );
        assert!(a.yaw.abs() < 1e-4, "yaw {}", a.yaw);
        assert!((a.score - 0.9).abs() < 1e-5 && a.class == CAR);
        assert!((a.size[0] - 4.0).abs() < 1e-4 && (a.size[1] - 2.0).abs() < 1e-4);
        let expected = [10.0, 5.0, 0.8];
        assert!(
            b.center.iter().zip(expected).all(|(x, e)| (x - e).abs() < 1e-5),
            "{b:?}"
        );
        assert!((b.yaw - 0.5).abs() < 1e-5 && (b.score - 0.8).abs() < 1e-5);
    }

    #[test]
    fn a_group_takes_its_majority_class_and_scores_its_share() {
        let votes = vec![vote(1.0, [0.0, 0.0, 0.0], 0.0); 10];
        let semantic = [1, 1, 1, 1, 1, 1, 2, 2, 2, 2];
        let groups = group_votes(&votes, &semantic, |c| c > 0, &VoteGrouping::default());
        assert_eq!(groups.len(), 1);
        assert_eq!(groups[0].boxed.class, 1);
        assert!((groups[0].boxed.score - 0.6).abs() < 1e-6);
    }
}
