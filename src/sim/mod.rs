//! The simulated drive log: a procedural urban street scanned by a rotating
//! multi-beam LiDAR on a moving vehicle, with ground truth for every point and
//! box, deterministic for a seed. It is lidarflow's built-in default input.

pub mod raycast;
pub mod scene;

use rayon::prelude::*;

use crate::frame::{Box3, ClassTable, Ecosystem, Frame, GroundTruth, PointCloud, Pose};
use crate::rng::{mix, unit, Rng};
use crate::weak_labels::{sample_weak_labels, LabelCount};
use raycast::Grid;
use scene::{road_z, Scene};

/// A spinning LiDAR: beams spread linearly in elevation, columns evenly in azimuth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sensor {
    /// Number of beams.
    pub beams: usize,
    /// Firings per beam per revolution.
    pub columns: usize,
    /// Elevation of the top beam, degrees.
    pub top_deg: f32,
    /// Elevation of the bottom beam, degrees.
    pub bottom_deg: f32,
    /// Maximum range, metres.
    pub max_range: f32,
    /// Range noise σ, metres.
    pub noise: f32,
    /// Share of returns randomly lost.
    pub dropout: f32,
    /// Mounting height above the road, metres.
    pub height: f32,
}

impl Sensor {
    /// Velodyne HDL-64E-like, as on the KITTI car: +2° … −24.8°, ~2000 columns.
    pub const HDL64: Sensor = Sensor {
        beams: 64,
        columns: 2000,
        top_deg: 2.0,
        bottom_deg: -24.8,
        max_range: 120.0,
        noise: 0.02,
        dropout: 0.04,
        height: 1.73,
    };
    /// VLP-32C-like: +15° … −25°.
    pub const VLP32: Sensor = Sensor {
        beams: 32,
        columns: 1800,
        top_deg: 15.0,
        bottom_deg: -25.0,
        max_range: 120.0,
        noise: 0.03,
        dropout: 0.04,
        height: 1.8,
    };
    /// OS1-128-like: +22.5° … −22.5°.
    pub const OS128: Sensor = Sensor {
        beams: 128,
        columns: 2048,
        top_deg: 22.5,
        bottom_deg: -22.5,
        max_range: 120.0,
        noise: 0.02,
        dropout: 0.04,
        height: 1.8,
    };

    /// A preset by name (`hdl64`, `vlp32`, `os128`).
    pub fn preset(name: &str) -> Option<Sensor> {
        match name {
            "hdl64" => Some(Self::HDL64),
            "vlp32" => Some(Self::VLP32),
            "os128" => Some(Self::OS128),
            _ => None,
        }
    }
}

/// Settings of a simulated drive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimConfig {
    /// Seed of the scene and the sensor noise.
    pub seed: u64,
    /// Frames in the drive (bounds the scene's length).
    pub frames: u64,
    /// The sensor.
    pub sensor: Sensor,
    /// Ego speed, m/s.
    pub speed: f32,
    /// Frame rate, Hz.
    pub rate_hz: f32,
    /// Weak labels per frame.
    pub labels: LabelCount,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            seed: 0,
            frames: 100,
            sensor: Sensor::HDL64,
            speed: 10.0,
            rate_hz: 10.0,
            labels: LabelCount::Count(20),
        }
    }
}

/// Epoch of simulated stamps: 2023-11-14T22:13:20Z.
pub const SIM_EPOCH_NS: u64 = 1_700_000_000_000_000_000;
/// Ego lane centre.
const EGO_Y: f32 = -1.75;

/// Renders frames of one drive.
pub struct Simulator {
    config: SimConfig,
    scene: Scene,
}

/// One return before it becomes a point.
#[derive(Clone, Copy, Default)]
struct Return {
    p: [f32; 3],
    intensity: f32,
    class: u16,
    instance: u32,
}

impl Simulator {
    /// A drive for `config`, its scene long enough for every frame.
    pub fn new(config: SimConfig, classes: &ClassTable) -> Self {
        let length = config.speed * config.frames.max(1) as f32 / config.rate_hz;
        let scene = Scene::generate(
            config.seed,
            -config.sensor.max_range - 10.0,
            length + config.sensor.max_range + 40.0,
            classes,
        );
        Self { config, scene }
    }

    /// The settings.
    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    /// The sensor position in the world at frame `k`.
    pub fn sensor_position(&self, k: u64) -> [f32; 3] {
        let x = self.config.speed * k as f32 / self.config.rate_hz;
        [x, EGO_Y, road_z(x, EGO_Y) + self.config.sensor.height]
    }

    /// The scene at frame `k`, indexed for casting, and the sensor position.
    pub fn grid(&self, k: u64) -> (Grid, [f32; 3]) {
        let origin = self.sensor_position(k);
        let (prims, _) = self.scene.at(k as f32 / self.config.rate_hz);
        (
            Grid::build(prims, [origin[0], origin[1]], self.config.sensor.max_range + 5.0, 4.0),
            origin,
        )
    }

    /// Render frame `k`: points in the sensor frame (`velo_link`), truth, weak labels, ego pose.
    pub fn frame(&self, k: u64) -> Frame {
        let c = &self.config;
        let s = &c.sensor;
        let t = k as f32 / c.rate_hz;
        let origin = self.sensor_position(k);
        let (prims, boxes) = self.scene.at(t);
        let grid = Grid::build(prims, [origin[0], origin[1]], s.max_range + 5.0, 4.0);
        let seed = mix(c.seed ^ mix(k.wrapping_add(0xA5A5)));
        let elevations: Vec<f32> = (0..s.beams)
            .map(|b| (s.top_deg + (s.bottom_deg - s.top_deg) * b as f32 / (s.beams.max(2) - 1) as f32).to_radians())
            .collect();
        let mut returns = vec![None::<Return>; s.beams * s.columns];
        returns.par_chunks_mut(s.beams).enumerate().for_each(|(col, out)| {
            let azimuth = std::f32::consts::TAU * col as f32 / s.columns as f32;
            let (sa, ca) = azimuth.sin_cos();
            for (b, slot) in out.iter_mut().enumerate() {
                let h = mix(seed ^ ((col as u64) << 8 | b as u64).wrapping_mul(0x9E37_79B9));
                if unit(h) < s.dropout {
                    continue;
                }
                let (se, ce) = elevations[b].sin_cos();
                let d = [ce * ca, ce * sa, se];
                let Some(hit) = grid.cast(origin, d, s.max_range) else {
                    continue;
                };
                let prim = grid.prim(hit.prim);
                // Gaussian range noise from two hashed uniforms.
                let (u1, u2) = (unit(mix(h ^ 1)).max(1e-7), unit(mix(h ^ 2)));
                let noise = s.noise * (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos();
                let r = hit.t + noise;
                let cos = (hit.normal[0] * d[0] + hit.normal[1] * d[1] + hit.normal[2] * d[2]).abs();
                let falloff = 1.0 - 0.3 * (hit.t / s.max_range);
                let intensity = (prim.reflectivity * (0.25 + 0.75 * cos) * falloff + 0.02 * (unit(mix(h ^ 3)) - 0.5))
                    .clamp(0.0, 1.0);
                *slot = Some(Return {
                    p: [r * d[0], r * d[1], r * d[2]],
                    intensity,
                    class: prim.class,
                    instance: prim.instance,
                });
            }
        });

        let n = returns.iter().filter(|r| r.is_some()).count();
        let mut points = PointCloud::with_capacity(n);
        let mut ring = Vec::with_capacity(n);
        let mut time = Vec::with_capacity(n);
        let mut semantic = Vec::with_capacity(n);
        let mut instance = Vec::with_capacity(n);
        for (i, r) in returns.iter().enumerate() {
            if let Some(r) = r {
                points.push(r.p[0], r.p[1], r.p[2], r.intensity);
                ring.push((i % s.beams) as u16);
                time.push((i / s.beams) as f32 / s.columns as f32 / c.rate_hz);
                semantic.push(r.class);
                instance.push(r.instance);
            }
        }
        points.ring = Some(ring);
        points.time = Some(time);

        // Boxes of the things seen with at least 5 points, in the sensor frame.
        let mut seen = std::collections::HashMap::<u32, usize>::new();
        for &i in instance.iter().filter(|&&i| i != 0) {
            *seen.entry(i).or_default() += 1;
        }
        let truth_boxes: Vec<Box3> = boxes
            .iter()
            .filter(|b| seen.get(&b.instance).is_some_and(|&count| count >= 5))
            .map(|b| Box3 {
                center: [
                    b.center[0] - origin[0],
                    b.center[1] - origin[1],
                    b.center[2] - origin[2],
                ],
                ..*b
            })
            .collect();

        let weak_labels = sample_weak_labels(&semantic, c.labels.of(n), &mut Rng::new(seed, 7));
        let stamp = SIM_EPOCH_NS + (k as f64 * 1e9 / c.rate_hz as f64) as u64;
        let mut frame = Frame::new(k, stamp, "velo_link", points);
        frame.topic = "/sim/velo/pointcloud".into();
        frame.ecosystem = Ecosystem::Ros2;
        frame.weak_labels = weak_labels;
        frame.truth = Some(GroundTruth {
            semantic: Some(semantic),
            instance: Some(instance),
            boxes: truth_boxes,
            ignore: Vec::new(),
        });
        frame.ego_pose = Some(Pose {
            translation: origin.map(|v| v as f64),
            rotation: [0.0, 0.0, 0.0, 1.0],
        });
        frame
    }
}
