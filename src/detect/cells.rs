//! Bird's-eye grid cells, as the ground grid, the split of objects at gaps
//! and the grouping of votes index them, and groups of points whose cells touch.

use rustc_hash::FxHashMap;

/// The cell of coordinate `v` on a grid of side `cell`: `(v / cell).floor()
/// as i32`, without the call to libm's `floorf` that plain x86-64 (no SSE4.1
/// rounding instruction) makes for `floor`, which took most of the ground
/// grid's time. Truncation, one lower for negative non-integers; it saturates
/// and maps NaN to 0 as `as i32` does.
#[inline(always)]
pub fn cell_index(v: f32, cell: f32) -> i32 {
    let q = v / cell;
    let t = q as i32;
    if (t as f32) > q {
        t.saturating_sub(1)
    } else {
        t
    }
}

/// The points of `points` (indices into `x`, `y`) grouped where their
/// bird's-eye cells of side `cell` touch (8-neighbours), largest group first,
/// ties by first point (not by the hash map's order: the same frame gives the
/// same groups, hence instance ids, in every process; the distributed run is
/// compared byte for byte with the single-process one). Each group keeps the
/// order of `points`.
pub fn touching_groups(points: &[u32], x: &[f32], y: &[f32], cell: f32) -> Vec<Vec<u32>> {
    let cell_of = |i: u32| {
        let i = i as usize;
        (cell_index(x[i], cell), cell_index(y[i], cell))
    };
    let mut cells: FxHashMap<(i32, i32), usize> = FxHashMap::default();
    for &p in points {
        cells.entry(cell_of(p)).or_insert(usize::MAX);
    }
    // Flood fill over occupied cells.
    let keys: Vec<(i32, i32)> = cells.keys().copied().collect();
    let mut groups = 0;
    for start in keys {
        if cells[&start] != usize::MAX {
            continue;
        }
        let mut stack = vec![start];
        cells.insert(start, groups);
        while let Some((cx, cy)) = stack.pop() {
            for dx in -1..=1 {
                for dy in -1..=1 {
                    let n = (cx + dx, cy + dy);
                    if cells.get(&n) == Some(&usize::MAX) {
                        cells.insert(n, groups);
                        stack.push(n);
                    }
                }
            }
        }
        groups += 1;
    }
    let mut out: Vec<Vec<u32>> = vec![Vec::new(); groups];
    for &p in points {
        out[cells[&cell_of(p)]].push(p);
    }
    out.sort_by_key(|group| (std::cmp::Reverse(group.len()), group[0]));
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    #[test]
    fn cell_index_equals_floor_everywhere() {
        let specials = [
            0.0,
            -0.0,
            0.3,
            -0.3,
            1.0,
            -1.0,
            2.5,
            -2.5,
            1e-30,
            -1e-30,
            8_388_607.5,
            -8_388_607.5,
            16_777_216.0,
            3e9,
            -3e9,
            f32::MAX,
            f32::MIN,
            f32::INFINITY,
            f32::NEG_INFINITY,
            f32::NAN,
        ];
        let mut rng = Rng::new(3, 0);
        let random = (0..100_000).map(|_| rng.range(-500.0, 500.0));
        for v in specials.into_iter().chain(random) {
            for cell in [1.0, 0.3, 0.05] {
                assert_eq!(cell_index(v, cell), (v / cell).floor() as i32, "{v} / {cell}");
            }
        }
    }
}
