//! Cropping: keep the points inside a box (PCL CropBox, bounds inclusive,
//! optionally the outside instead as `setNegative`), within a range and a
//! field of view of the sensor, and outside the ego vehicle's own box.

use nalgebra::Point3;

use super::check_unannotated;
use crate::error::Result;
use crate::frame::Frame;

/// An axis-aligned box in the cloud's frame, bounds inclusive.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aabb {
    /// Smallest x, y, z.
    pub min: [f32; 3],
    /// Largest x, y, z.
    pub max: [f32; 3],
}

impl Aabb {
    /// From `[x_min, x_max, y_min, y_max, z_min, z_max]`, as pipeline files write it.
    pub fn from_bounds(b: [f32; 6]) -> Self {
        Self {
            min: [b[0], b[2], b[4]],
            max: [b[1], b[3], b[5]],
        }
    }

    /// Whether `p` is inside or on the boundary.
    pub fn contains(&self, p: [f32; 3]) -> bool {
        (0..3).all(|a| p[a] >= self.min[a] && p[a] <= self.max[a])
    }
}

/// What [`crop`] keeps. Every limit left `None` keeps everything.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CropConfig {
    /// Keep points inside this box.
    pub inside: Option<Aabb>,
    /// Keep the points outside `inside` instead (PCL's `setNegative`).
    pub negative: bool,
    /// Keep points whose distance from the sensor is in `[min, max]`, metres.
    pub range: Option<[f32; 2]>,
    /// Keep points whose azimuth (degrees, counter-clockwise from +x) is in
    /// `[from, to]`, read counter-clockwise: `[-45, 45]` is the front quarter,
    /// `[135, -135]` the back.
    pub azimuth: Option<[f32; 2]>,
    /// Keep points whose elevation above the sensor's xy plane (degrees) is in `[min, max]`.
    pub elevation: Option<[f32; 2]>,
    /// Remove the points inside this box: the vehicle's own returns.
    pub ego: Option<Aabb>,
    /// Where the sensor is in the cloud's frame, range and angles measured
    /// from it; `None`: the frame's own [`Frame::sensor_origin`].
    pub sensor: Option<[f32; 3]>,
}

impl CropConfig {
    /// Whether point `p` passes every limit, the sensor at `sensor`.
    pub fn keeps(&self, p: [f32; 3], sensor: [f32; 3]) -> bool {
        if let Some(b) = &self.inside {
            if b.contains(p) == self.negative {
                return false;
            }
        }
        if self.ego.is_some_and(|ego| ego.contains(p)) {
            return false;
        }
        let d = Point3::from(p) - Point3::from(sensor);
        if let Some([lo, hi]) = self.range {
            let r = d.norm();
            if r < lo || r > hi {
                return false;
            }
        }
        if let Some([from, to]) = self.azimuth {
            let az = d.y.atan2(d.x).to_degrees();
            if !within_arc(az, from, to) {
                return false;
            }
        }
        if let Some([lo, hi]) = self.elevation {
            let el = d.z.atan2(d.x.hypot(d.y)).to_degrees();
            if el < lo || el > hi {
                return false;
            }
        }
        true
    }
}

/// Whether angle `a` (degrees) lies on the arc from `from` counter-clockwise to `to`.
fn within_arc(a: f32, from: f32, to: f32) -> bool {
    let span = (to - from).rem_euclid(360.0);
    if span == 0.0 && to != from {
        return true; // a full turn
    }
    (a - from).rem_euclid(360.0) <= span
}

/// Crop the frame's working cloud; returns how many points were removed.
pub fn crop(frame: &mut Frame, config: &CropConfig) -> Result<usize> {
    check_unannotated(frame, "crop")?;
    let sensor = config.sensor.unwrap_or(frame.sensor_origin);
    let keep: Vec<bool> = (0..frame.len())
        .map(|i| config.keeps(frame.points.position(i), sensor))
        .collect();
    let removed = keep.iter().filter(|&&k| !k).count();
    if removed > 0 {
        frame.retain_points(&keep);
    }
    Ok(removed)
}
