//! Compare simulated frames with the real KITTI sweeps: points per frame, range
//! histogram, share of ground points, intensity; and a bird's-eye picture of
//! one frame of each (written to docs/img/).
//!
//! `cargo run --release --example sim_vs_kitti -- ../shared/data/kitti/000000.bin ../shared/data/kitti/000003.bin`

mod common;

use std::path::Path;

use lidarflow::convert::kitti::read_velodyne;
use lidarflow::sim::{SimConfig, Simulator};
use lidarflow::{ClassTable, PointCloud};

const HALF: f32 = 50.0;
/// Below this height in the sensor frame a point counts as ground (the sensor is ~1.73 m up).
const GROUND_Z: f32 = -1.35;
const BINS: [f32; 6] = [0.0, 10.0, 20.0, 40.0, 80.0, f32::INFINITY];

struct Stats {
    points: f64,
    ranges: [f64; 5],
    ground: f64,
    intensity: f64,
}

fn stats(clouds: &[PointCloud]) -> Stats {
    let mut s = Stats {
        points: 0.0,
        ranges: [0.0; 5],
        ground: 0.0,
        intensity: 0.0,
    };
    let total: usize = clouds.iter().map(|c| c.len()).sum();
    for c in clouds {
        for i in 0..c.len() {
            let r = (c.x[i] * c.x[i] + c.y[i] * c.y[i] + c.z[i] * c.z[i]).sqrt();
            let bin = BINS.windows(2).position(|w| r >= w[0] && r < w[1]).unwrap();
            s.ranges[bin] += 1.0 / total as f64;
            if c.z[i] < GROUND_Z {
                s.ground += 1.0 / total as f64;
            }
            s.intensity += c.intensity[i] as f64 / total as f64;
        }
    }
    s.points = total as f64 / clouds.len() as f64;
    s
}

fn height_colour(z: f32) -> [u8; 3] {
    let t = ((z + 2.0) / 4.0).clamp(0.0, 1.0);
    [
        (255.0 * t) as u8,
        (255.0 * (1.0 - (2.0 * t - 1.0).abs())) as u8,
        (255.0 * (1.0 - t)) as u8,
    ]
}

fn main() {
    let kitti: Vec<PointCloud> = std::env::args()
        .skip(1)
        .map(|p| read_velodyne(Path::new(&p)).expect("read .bin"))
        .collect();
    let classes = ClassTable::default();
    let sim = Simulator::new(
        SimConfig {
            frames: 20,
            ..Default::default()
        },
        &classes,
    );
    let frames: Vec<_> = (0..20).step_by(2).map(|k| sim.frame(k)).collect();
    let sim_clouds: Vec<PointCloud> = frames.iter().map(|f| f.points.clone()).collect();
    let ground_classes = ["road", "parking", "sidewalk", "other-ground", "terrain"].map(|n| classes.id(n).unwrap());
    let truth_ground: f64 = frames
        .iter()
        .map(|f| {
            f.truth
                .as_ref()
                .unwrap()
                .semantic
                .as_ref()
                .unwrap()
                .iter()
                .filter(|c| ground_classes.contains(c))
                .count() as f64
        })
        .sum::<f64>()
        / sim_clouds.iter().map(|c| c.len()).sum::<usize>() as f64;

    std::fs::create_dir_all("docs/img").unwrap();
    let semantic = frames[5].truth.as_ref().unwrap().semantic.clone().unwrap();
    common::bird_eye_png(
        &frames[5].points,
        HALF,
        |i| classes.get(semantic[i]).unwrap().color,
        Path::new("docs/img/sim_frame10_semantic.png"),
    );
    common::bird_eye_png(
        &frames[5].points,
        HALF,
        |i| height_colour(frames[5].points.z[i]),
        Path::new("docs/img/sim_frame10_height.png"),
    );
    if let Some(k) = kitti.first() {
        common::bird_eye_png(
            k,
            HALF,
            |i| height_colour(k.z[i]),
            Path::new("docs/img/kitti_000000_height.png"),
        );
    }

    let s = stats(&sim_clouds);
    println!(
        "\n| | simulated (seed 0, 10 frames) | KITTI ({} sweeps) |\n|---|---|---|",
        kitti.len()
    );
    let k = (!kitti.is_empty()).then(|| stats(&kitti));
    let kv = |f: &dyn Fn(&Stats) -> String| k.as_ref().map_or("-".into(), f);
    println!(
        "| points per frame | {:.0} | {} |",
        s.points,
        kv(&|k| format!("{:.0}", k.points))
    );
    for (b, w) in BINS.windows(2).enumerate() {
        let label = if w[1].is_finite() {
            format!("range {}-{} m", w[0], w[1])
        } else {
            format!("range >= {} m", w[0])
        };
        println!(
            "| {label} | {:.1}% | {} |",
            100.0 * s.ranges[b],
            kv(&|k| format!("{:.1}%", 100.0 * k.ranges[b]))
        );
    }
    println!(
        "| ground (z < {GROUND_Z} m in the sensor frame) | {:.1}% | {} |",
        100.0 * s.ground,
        kv(&|k| format!("{:.1}%", 100.0 * k.ground))
    );
    println!("| ground by truth class | {:.1}% | - |", 100.0 * truth_ground);
    println!(
        "| mean intensity | {:.3} | {} |",
        s.intensity,
        kv(&|k| format!("{:.3}", k.intensity))
    );
}
