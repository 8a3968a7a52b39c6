//! The ground's height under an object: the points the network calls ground
//! (road, parking, sidewalk, other-ground, terrain) averaged per bird's-eye
//! cell, read around the object. Boxes reach down to it.

use std::collections::HashMap;

use crate::frame::ClassTable;

/// Cell side, metres.
const CELL: f32 = 1.0;
/// Cells read around an object's centre in each direction (a car's half length and a margin).
const REACH: i32 = 3;
/// The classes that are ground.
const GROUND_CLASSES: [&str; 5] = ["road", "parking", "sidewalk", "other-ground", "terrain"];

/// Mean height of the ground points per bird's-eye cell.
#[derive(Debug, Clone, Default)]
pub struct GroundGrid {
    cells: HashMap<(i32, i32), (f32, u32)>,
}

fn cell_of(x: f32, y: f32) -> (i32, i32) {
    ((x / CELL).floor() as i32, (y / CELL).floor() as i32)
}

impl GroundGrid {
    /// The grid of the points whose class (`semantic`) is a ground class.
    pub fn new(x: &[f32], y: &[f32], z: &[f32], semantic: &[u16], classes: &ClassTable) -> Self {
        let ground: Vec<u16> = GROUND_CLASSES.iter().filter_map(|name| classes.id(name)).collect();
        let mut cells: HashMap<(i32, i32), (f32, u32)> = HashMap::new();
        for i in 0..x.len() {
            if ground.contains(&semantic[i]) {
                let c = cells.entry(cell_of(x[i], y[i])).or_default();
                c.0 += z[i];
                c.1 += 1;
            }
        }
        Self { cells }
    }

    /// The ground's height near (x, y): the mean over the cells within
    /// [`REACH`] cells that hold ground points, nearest ring first (so a kerb
    /// further off does not lift a car's box); `None` when there are none.
    pub fn height_near(&self, x: f32, y: f32) -> Option<f32> {
        let (cx, cy) = cell_of(x, y);
        for reach in 1..=REACH {
            let (mut sum, mut n) = (0.0, 0u32);
            for dx in -reach..=reach {
                for dy in -reach..=reach {
                    if let Some((s, k)) = self.cells.get(&(cx + dx, cy + dy)) {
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
