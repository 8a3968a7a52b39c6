//! Simulator speed: frames per second on 1 and 2 threads, and the grid's
//! per-ray cost against testing every primitive (the brute-force peer).

use std::time::Instant;

use super::median;
use lidarflow::error::{Error, Result};
use lidarflow::frame::ClassTable;
use lidarflow::sim::{SimConfig, Simulator};

/// Run the benchmark over `frames` frames; returns the report text.
pub fn run(frames: u64) -> Result<String> {
    let classes = ClassTable::default();
    let sim = Simulator::new(
        SimConfig {
            frames,
            ..Default::default()
        },
        &classes,
    );
    let s = sim.config().sensor;
    let mut out = format!(
        "sim: HDL-64E-like, {} beams x {} columns, {frames} frames\n\n",
        s.beams, s.columns
    );
    out += &format!(
        "{:<10} {:>12} {:>10} {:>12}\n",
        "threads", "ms/frame", "frames/s", "points/frame"
    );
    for threads in [1, 2] {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| Error::msg(e.to_string()))?;
        let mut times = Vec::new();
        let mut points = 0;
        pool.install(|| {
            for k in 0..frames {
                let t = Instant::now();
                points += sim.frame(k).len();
                times.push(t.elapsed().as_secs_f64() * 1e3);
            }
        });
        let ms = median(times);
        out += &format!(
            "{:<10} {:>12.1} {:>10.1} {:>12}\n",
            threads,
            ms,
            1e3 / ms,
            points / frames as usize
        );
    }
    // Per-ray cost: the same 4,000 rays through the grid and against every primitive.
    let (grid, origin) = sim.grid(0);
    let rays: Vec<[f32; 3]> = (0..4000)
        .map(|i| {
            let (az, el) = (
                i as f32 * 0.0157,
                (2.0 - 26.8 * ((i * 7) % 64) as f32 / 63.0).to_radians(),
            );
            [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()]
        })
        .collect();
    let time = |f: &dyn Fn([f32; 3]) -> Option<u32>| {
        let t = Instant::now();
        let hits: Vec<Option<u32>> = rays.iter().map(|&d| f(d)).collect();
        (t.elapsed().as_secs_f64() * 1e6 / rays.len() as f64, hits)
    };
    let (grid_us, a) = time(&|d| grid.cast(origin, d, s.max_range).map(|h| h.prim));
    let (brute_us, b) = time(&|d| grid.cast_brute(origin, d, s.max_range).map(|h| h.prim));
    if a != b {
        return Err(Error::msg("grid and brute-force casts disagree"));
    }
    out += &format!(
        "\nper ray (one thread, {} primitives in range): grid {:.3} µs, every primitive {:.3} µs ({:.0}x)\ngoal: >= 10 frames/s of 120k points on 2 cores\n",
        grid.len(),
        grid_us,
        brute_us,
        brute_us / grid_us
    );
    Ok(out)
}
