//! The ground's height under an object: the points the network calls ground
//! (road, parking, sidewalk, other-ground, terrain) averaged per bird's-eye
//! cell, read around the object. Boxes reach down to it.

use rustc_hash::FxHashMap;

use super::cells::cell_index;
use crate::frame::ClassTable;

/// Cell side, metres.
const CELL: f32 = 1.0;
/// Cells read around an object's centre in each direction (a car's half length and a margin).
const REACH: i32 = 3;
/// The classes that are ground.
const GROUND_CLASSES: [&str; 5] = ["road", "parking", "sidewalk", "other-ground", "terrain"];

/// Cells a dense grid may hold (8 bytes each); ground spread wider than this
/// (a cloud over a kilometre across) is kept sparse.
const MAX_DENSE_CELLS: usize = 1 << 20;

/// Mean height of the ground points per bird's-eye cell.
#[derive(Debug, Clone)]
pub struct GroundGrid {
    cells: Cells,
    /// Cell side, metres.
    cell: f32,
    /// Cells read around a point in each direction.
    reach: i32,
}

/// The (sum of heights, points) of each cell: a dense array over the ground's
/// extent (a sweep's ground is a few hundred metres across), else a map.
#[derive(Debug, Clone)]
enum Cells {
    Dense {
        /// The lowest cell.
        origin: (i32, i32),
        /// Cells along x and y.
        size: (i32, i32),
        sums: Vec<(f32, u32)>,
    },
    Sparse(FxHashMap<(i32, i32), (f32, u32)>),
}

/// A cell and its (sum of heights, points).
type CellSum = ((i32, i32), (f32, u32));

impl Cells {
    fn get(&self, (cx, cy): (i32, i32)) -> Option<(f32, u32)> {
        match self {
            Cells::Dense { origin, size, sums } => {
                let (i, j) = (cx.checked_sub(origin.0)?, cy.checked_sub(origin.1)?);
                if i < 0 || j < 0 || i >= size.0 || j >= size.1 {
                    return None;
                }
                let c = sums[i as usize * size.1 as usize + j as usize];
                (c.1 > 0).then_some(c)
            }
            Cells::Sparse(map) => map.get(&(cx, cy)).copied(),
        }
    }

    /// The cells of the (cell, (sum of heights, points)) items `sums` gives
    /// (called twice: extent, then sums; a cell may come more than once),
    /// dense where their extent holds at most `max_dense` cells.
    fn summed<I>(sums: impl Fn() -> I, max_dense: usize) -> Self
    where
        I: Iterator<Item = CellSum>,
    {
        let (lo, hi) = sums().fold(((i32::MAX, i32::MAX), (i32::MIN, i32::MIN)), |(lo, hi), (c, _)| {
            ((lo.0.min(c.0), lo.1.min(c.1)), (hi.0.max(c.0), hi.1.max(c.1)))
        });
        let span = |a: i32, b: i32| (b as i64 - a as i64 + 1).max(0) as usize;
        let (w, h) = (span(lo.0, hi.0), span(lo.1, hi.1));
        if w.saturating_mul(h) <= max_dense {
            let mut cells = vec![(0f32, 0u32); w * h];
            for ((cx, cy), (s, n)) in sums() {
                let c = &mut cells[(cx - lo.0) as usize * h + (cy - lo.1) as usize];
                c.0 += s;
                c.1 += n;
            }
            Cells::Dense {
                origin: lo,
                size: (w as i32, h as i32),
                sums: cells,
            }
        } else {
            let mut map: FxHashMap<(i32, i32), (f32, u32)> = FxHashMap::default();
            for (c, (s, n)) in sums() {
                let c = map.entry(c).or_default();
                c.0 += s;
                c.1 += n;
            }
            Cells::Sparse(map)
        }
    }

    /// The cells holding ground points, with their (sum of heights, points).
    fn occupied(&self) -> Box<dyn Iterator<Item = CellSum> + '_> {
        match self {
            Cells::Dense { origin, size, sums } => {
                Box::new(sums.iter().enumerate().filter(|(_, c)| c.1 > 0).map(move |(k, &c)| {
                    let (i, j) = (k as i32 / size.1, k as i32 % size.1);
                    ((origin.0 + i, origin.1 + j), c)
                }))
            }
            Cells::Sparse(map) => Box::new(map.iter().map(|(&c, &sum)| (c, sum))),
        }
    }
}

impl GroundGrid {
    /// The grid of the points whose class (`semantic`) is a ground class.
    pub fn new(x: &[f32], y: &[f32], z: &[f32], semantic: &[u16], classes: &ClassTable) -> Self {
        Self::with_dense_limit([x, y, z], semantic, classes, CELL, REACH, MAX_DENSE_CELLS)
    }

    /// The same ground in cells of side `cell` metres (a whole multiple of
    /// this grid's), read `reach` cells around a point: a coarse grid knows
    /// the ground under far objects, between whose scan lines a fine one holds
    /// no ground point. Summed from this grid's cells, not from the points:
    /// a pass over the cells costs a fraction of one over the sweep.
    pub fn coarsened(&self, cell: f32, reach: i32) -> Self {
        let factor = (cell / self.cell).round() as i32;
        assert!(
            factor >= 1 && factor as f32 * self.cell == cell,
            "a coarse ground cell of {cell} m holds no whole number of {} m cells",
            self.cell
        );
        let coarse = |(cx, cy): (i32, i32)| (cx.div_euclid(factor), cy.div_euclid(factor));
        let cells = Cells::summed(
            || self.cells.occupied().map(|(c, sum)| (coarse(c), sum)),
            MAX_DENSE_CELLS,
        );
        Self { cells, cell, reach }
    }

    fn with_dense_limit(
        [x, y, z]: [&[f32]; 3],
        semantic: &[u16],
        classes: &ClassTable,
        cell: f32,
        reach: i32,
        max_dense: usize,
    ) -> Self {
        let cell_of = |x: f32, y: f32| (cell_index(x, cell), cell_index(y, cell));
        let ground: Vec<u16> = GROUND_CLASSES.iter().filter_map(|name| classes.id(name)).collect();
        let is_ground: Vec<bool> = (0..=ground.iter().copied().max().unwrap_or(0))
            .map(|c| ground.contains(&c))
            .collect();
        let ground_points = || {
            (0..x.len())
                .filter(|&i| is_ground.get(semantic[i] as usize).copied().unwrap_or(false))
                .map(|i| (cell_of(x[i], y[i]), (z[i], 1)))
        };
        let cells = Cells::summed(ground_points, max_dense);
        Self { cells, cell, reach }
    }

    /// Cell side, metres: every point of a cell gets the same [`Self::height_near`].
    pub fn cell(&self) -> f32 {
        self.cell
    }

    /// The ground's height near (x, y): the mean over the cells within the
    /// grid's reach ([`REACH`] for [`Self::new`]) that hold ground points,
    /// nearest ring first (so a kerb further off does not lift a car's box);
    /// `None` when there are none.
    pub fn height_near(&self, x: f32, y: f32) -> Option<f32> {
        let (cx, cy) = (cell_index(x, self.cell), cell_index(y, self.cell));
        for reach in 1..=self.reach {
            let (mut sum, mut n) = (0.0, 0u32);
            for dx in -reach..=reach {
                for dy in -reach..=reach {
                    if let Some((s, k)) = self.cells.get((cx + dx, cy + dy)) {
                        sum += s;
                        n += k;
                    }
                }
            }
            if n > 0 {
                return Some(sum / n as f32);
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Road points spread over 120 m at varied heights: each coarsened grid
    /// (5 m and 40 m cells from the 1 m one, dense and sparse) reads the same
    /// ground heights as a grid built with those cells from the points.
    #[test]
    fn a_coarsened_grid_reads_as_one_built_from_the_points_with_its_cells() {
        let classes = ClassTable::default();
        let road = classes.id("road").unwrap();
        let mut rng = crate::rng::Rng::new(3, 0);
        let n = 2_000;
        let x: Vec<f32> = (0..n).map(|_| rng.range(-60.0, 60.0)).collect();
        let y: Vec<f32> = (0..n).map(|_| rng.range(-60.0, 60.0)).collect();
        let z: Vec<f32> = (0..n).map(|_| rng.range(-2.0, 1.0)).collect();
        let semantic = vec![road; n];
        for limit in [MAX_DENSE_CELLS, 1] {
            let fine = GroundGrid::with_dense_limit([&x, &y, &z], &semantic, &classes, CELL, REACH, limit);
            for (cell, reach) in [(5.0, 2), (40.0, 1)] {
                let coarse = fine.coarsened(cell, reach);
                let direct = GroundGrid::with_dense_limit([&x, &y, &z], &semantic, &classes, cell, reach, limit);
                assert_eq!(coarse.cell(), cell);
                for k in 0..400 {
                    let (px, py) = (-150.0 + 0.75 * k as f32, 97.0 - 0.5 * k as f32);
                    let (a, b) = (coarse.height_near(px, py), direct.height_near(px, py));
                    assert_eq!(a.is_some(), b.is_some(), "at ({px}, {py}), {cell} m cells");
                    if let (Some(a), Some(b)) = (a, b) {
                        assert!((a - b).abs() < 1e-4, "at ({px}, {py}), {cell} m cells: {a} against {b}");
                    }
                }
            }
        }
    }

    /// Road points at known heights, a car's points that are not ground, and
    /// one road point 3 km off (a dense grid of 3,001 cells; with a limit of
    /// one cell the same points are kept sparse): both layouts give the
    /// hand-computed means, nearest ring first.
    #[test]
    fn the_ground_height_is_the_mean_of_the_nearest_ring_holding_ground_in_both_layouts() {
        let classes = ClassTable::default();
        let (road, car) = (classes.id("road").unwrap(), classes.id("car").unwrap());
        // (x, y, z, class): two road points in cell (0, 0), one in (2, 0), a car point in (1, 0).
        let points = [
            (0.2, 0.3, -1.0, road),
            (0.7, 0.6, -2.0, road),
            (2.5, 0.5, -4.0, road),
            (1.5, 0.5, 5.0, car),
            (3000.5, 0.5, 9.0, road),
        ];
        let x: Vec<f32> = points.iter().map(|p| p.0).collect();
        let y: Vec<f32> = points.iter().map(|p| p.1).collect();
        let z: Vec<f32> = points.iter().map(|p| p.2).collect();
        let semantic: Vec<u16> = points.iter().map(|p| p.3).collect();
        for limit in [MAX_DENSE_CELLS, 1] {
            let grid = GroundGrid::with_dense_limit([&x, &y, &z], &semantic, &classes, CELL, REACH, limit);
            assert_eq!(matches!(grid.cells, Cells::Dense { .. }), limit == MAX_DENSE_CELLS);
            // Around (1, 0): ring 1 holds (0, 0) and (2, 0); the car's cell is no ground.
            assert_eq!(grid.height_near(1.5, 0.5), Some((-1.0 - 2.0 - 4.0) / 3.0));
            // Around (-1, 0): ring 1 holds (0, 0) only.
            assert_eq!(grid.height_near(-0.5, 0.5), Some(-1.5));
            // Around (-3, 0): only ring 3 reaches (0, 0).
            assert_eq!(grid.height_near(-2.5, 0.5), Some(-1.5));
            assert_eq!(grid.height_near(-4.5, 0.5), None);
            assert_eq!(grid.height_near(3001.0, 0.5), Some(9.0));
        }
    }
}
