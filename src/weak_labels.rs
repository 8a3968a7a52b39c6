//! Weak labels: how many points of a frame get one, and which.
//!
//! The simulator, the KITTI converter and the benchmarks all sample weak labels
//! the same way, so a figure measured on one input means the same on another.

use crate::error::{Error, Result};
use crate::frame::WeakLabel;
use crate::rng::Rng;

/// How many points per frame get a weak label.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LabelCount {
    /// A fixed number (the paper: 20, 50, 100 or 200).
    Count(usize),
    /// A share of the frame's points (`0.1%` = 0.001).
    Fraction(f64),
}

impl LabelCount {
    /// Parse `20`, `0.1%` or `0.001`.
    pub fn parse(text: &str) -> Result<Self> {
        let bad = || {
            Error::msg(format!(
                "labels per frame '{text}': expected a count (20) or a share (0.1% or 0.001)"
            ))
        };
        if let Some(pct) = text.strip_suffix('%') {
            let v: f64 = pct.trim().parse().map_err(|_| bad())?;
            return if (0.0..=100.0).contains(&v) {
                Ok(Self::Fraction(v / 100.0))
            } else {
                Err(bad())
            };
        }
        if let Ok(n) = text.trim().parse::<usize>() {
            return Ok(Self::Count(n));
        }
        let v: f64 = text.trim().parse().map_err(|_| bad())?;
        if (0.0..1.0).contains(&v) {
            Ok(Self::Fraction(v))
        } else {
            Err(bad())
        }
    }

    /// Labels for a frame of `n` points.
    pub fn of(self, n: usize) -> usize {
        match self {
            Self::Count(c) => c.min(n),
            Self::Fraction(f) => ((n as f64 * f).round() as usize).min(n),
        }
    }
}

/// Pick `count` distinct labelled points (class ≠ 0) at random with `rng`;
/// each keeps its true class. Deterministic for the generator's seed.
pub fn sample_weak_labels(semantic: &[u16], count: usize, rng: &mut Rng) -> Vec<WeakLabel> {
    let candidates: Vec<u32> = (0..semantic.len() as u32)
        .filter(|&i| semantic[i as usize] != 0)
        .collect();
    let mut picked = std::collections::BTreeSet::new();
    let count = count.min(candidates.len());
    while picked.len() < count {
        picked.insert(candidates[rng.below(candidates.len())]);
    }
    picked
        .into_iter()
        .map(|point| WeakLabel {
            point,
            class: semantic[point as usize],
        })
        .collect()
}
