//! Bird's-eye grid cells, as the ground grid, the split of objects at gaps
//! and the grouping of votes index them.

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
