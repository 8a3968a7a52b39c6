//! The range view: a spinning sensor's cloud as a rings × azimuth image, the
//! network's input features per pixel, and labels back from pixels to every
//! point (RangeNet++-style: the pixel, then a k-nearest vote by range in a
//! small image window, so that points hidden behind a pixel's winner and the
//! pixels' blurred borders are labelled by what lies at their own range).

use serde::{Deserialize, Serialize};

use crate::frame::PointCloud;

/// No pixel (a point outside the image) or no point (an empty pixel).
pub const NONE: u32 = u32::MAX;

/// Input channels per pixel: range, x, y, z, intensity, normal (3), curvature, occupied.
pub const INPUT_CHANNELS: usize = 10;
/// Input channel of the sensor-relative x (y follows it).
pub const FEATURE_X: usize = 1;
/// Input channel of the normal's x (y and z follow it).
pub const FEATURE_NORMAL: usize = 5;

/// How clouds are laid out as images, and how their intensity is scaled into
/// the network's input.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RangeView {
    /// Image rows (beams).
    pub rows: usize,
    /// Image columns (azimuth bins over `azimuth_span_deg`).
    pub cols: usize,
    /// Elevation of the top row, degrees, for clouds without a `ring` field.
    pub fov_up_deg: f32,
    /// Elevation of the bottom row, degrees.
    pub fov_down_deg: f32,
    /// Azimuth the columns cover, degrees, centred on forward: 360 for a
    /// spinning sensor (the image wraps around), less for a forward-looking
    /// one (points outside it have no pixel and take class 0).
    #[serde(default = "full_turn")]
    pub azimuth_span_deg: f32,
    /// Intensity is multiplied by this in the input, so that every sensor
    /// feeds roughly 0-1: 1 for KITTI's reflectance and the simulator, 1/200
    /// for a sensor reporting 0-200.
    #[serde(default = "unit_scale")]
    pub intensity_scale: f32,
}

fn full_turn() -> f32 {
    360.0
}

fn unit_scale() -> f32 {
    1.0
}

impl RangeView {
    /// HDL-64E (KITTI): 64 rows × 512 columns, +3° … −25° when rings are unknown.
    pub const HDL64: RangeView = RangeView {
        rows: 64,
        cols: 512,
        fov_up_deg: 3.0,
        fov_down_deg: -25.0,
        azimuth_span_deg: 360.0,
        intensity_scale: 1.0,
    };

    /// Pixels per image.
    pub fn pixels(&self) -> usize {
        self.rows * self.cols
    }

    /// Whether the columns go all the way round (the first and last are neighbours).
    pub fn wraps(&self) -> bool {
        self.azimuth_span_deg >= 360.0
    }

    /// The column of a sensor-relative direction, `None` outside the span:
    /// forward in the middle, left (positive azimuth) towards column 0.
    fn column(&self, x: f32, y: f32) -> Option<usize> {
        let cols = self.cols as f32;
        let u = 0.5 - y.atan2(x) / self.azimuth_span_deg.to_radians();
        let col = (u * cols).floor();
        if self.wraps() {
            Some((col as isize).rem_euclid(self.cols as isize) as usize)
        } else {
            (0.0..cols).contains(&col).then_some(col as usize)
        }
    }

    /// Lay `points` out as an image. The row is the point's `ring` when the
    /// cloud has one with fewer rings than rows (ring 0 = the top beam, as the
    /// simulator and Velodyne drivers number them after sorting by elevation),
    /// else its elevation binned over the field of view; the column is its
    /// azimuth, forward in the middle. Each pixel keeps its nearest point.
    /// Range and angles are measured from `origin`, the sensor's position in
    /// the cloud's coordinates.
    pub fn project(&self, points: &PointCloud, origin: [f32; 3]) -> RangeImage {
        let n = points.len();
        let (rows, cols) = (self.rows, self.cols);
        let rings = points
            .ring
            .as_ref()
            .filter(|r| r.len() == n && r.iter().all(|&v| (v as usize) < rows));
        let (up, down) = (self.fov_up_deg.to_radians(), self.fov_down_deg.to_radians());
        let mut pixel_of_point = vec![NONE; n];
        let mut range_of_point = vec![0f32; n];
        let mut winner = vec![NONE; rows * cols];
        let mut range = vec![f32::INFINITY; rows * cols];
        for i in 0..n {
            let [x, y, z] = sensor_relative(points.position(i), origin);
            let r = (x * x + y * y + z * z).sqrt();
            range_of_point[i] = r;
            if !r.is_finite() || r < 1e-3 {
                continue;
            }
            let row = match rings {
                Some(ring) => ring[i] as usize,
                None => {
                    let elevation = (z / r).asin();
                    let v = (up - elevation) / (up - down);
                    (v * rows as f32).floor().clamp(0.0, rows as f32 - 1.0) as usize
                }
            };
            let Some(col) = self.column(x, y) else {
                continue;
            };
            let p = row * cols + col;
            pixel_of_point[i] = p as u32;
            if r < range[p] {
                range[p] = r;
                winner[p] = i as u32;
            }
        }
        RangeImage {
            view: *self,
            origin,
            pixel_of_point,
            range_of_point,
            winner,
        }
    }
}

/// One point's input features ([`INPUT_CHANNELS`]): range / 50 m, x and y /
/// 50 m, z / 3 m (sensor-relative), the scaled intensity, the normal,
/// curvature × 10, and 1 (a point is there).
pub fn point_features(
    relative: [f32; 3],
    range: f32,
    intensity: f32,
    normal: [f32; 3],
    curvature: f32,
) -> [f32; INPUT_CHANNELS] {
    let [x, y, z] = relative;
    [
        range / 50.0,
        x / 50.0,
        y / 50.0,
        z / 3.0,
        intensity,
        normal[0],
        normal[1],
        normal[2],
        curvature * 10.0,
        1.0,
    ]
}

/// A point's position relative to the sensor.
fn sensor_relative(p: [f32; 3], origin: [f32; 3]) -> [f32; 3] {
    [p[0] - origin[0], p[1] - origin[1], p[2] - origin[2]]
}

/// A cloud laid out by [`RangeView::project`].
#[derive(Debug, Clone)]
pub struct RangeImage {
    /// The layout.
    pub view: RangeView,
    /// The sensor's position the image was taken from.
    pub origin: [f32; 3],
    /// Pixel of each point (`row * cols + col`), [`NONE`] for points at the origin.
    pub pixel_of_point: Vec<u32>,
    /// Range of each point, metres.
    pub range_of_point: Vec<f32>,
    /// The nearest point of each pixel, [`NONE`] where empty.
    pub winner: Vec<u32>,
}

impl RangeImage {
    /// Occupied pixels.
    pub fn occupied(&self) -> usize {
        self.winner.iter().filter(|&&w| w != NONE).count()
    }

    /// The network's input, channel-major (`[INPUT_CHANNELS, rows, cols]`):
    /// each pixel's winner's [`point_features`]. Empty pixels are all zero.
    pub fn features(&self, points: &PointCloud, normals: Option<&[[f32; 3]]>, curvature: Option<&[f32]>) -> Vec<f32> {
        let plane = self.view.pixels();
        let mut out = vec![0f32; INPUT_CHANNELS * plane];
        for (p, &w) in self.winner.iter().enumerate() {
            if w == NONE {
                continue;
            }
            let i = w as usize;
            let values = point_features(
                sensor_relative(points.position(i), self.origin),
                self.range_of_point[i],
                points.intensity[i] * self.view.intensity_scale,
                normals.map_or([0.0; 3], |n| n[i]),
                curvature.map_or(0.0, |c| c[i]),
            );
            for (c, v) in values.into_iter().enumerate() {
                out[c * plane + p] = v;
            }
        }
        out
    }

    /// A per-point value read at the pixel's winner (`fill` for empty pixels).
    pub fn per_pixel<T: Copy>(&self, per_point: &[T], fill: T) -> Vec<T> {
        self.winner
            .iter()
            .map(|&w| if w == NONE { fill } else { per_point[w as usize] })
            .collect()
    }

    /// Labels for every point from per-pixel classes and scores: each point
    /// votes among the `k` pixels of the `window` × `window` neighbourhood of
    /// its own pixel whose range is nearest its own, within `cutoff` metres;
    /// the majority class wins (ties to the nearer pixel), its score the best
    /// voter's. A point with no voter takes its own pixel's class.
    pub fn labels_to_points(&self, class: &[u16], score: &[f32], vote: Vote) -> (Vec<u16>, Vec<f32>) {
        use rayon::prelude::*;
        // The range of each pixel's winner, NaN where empty (never within the cutoff):
        // one read per window pixel instead of two dependent ones.
        let pixel_range = self.per_pixel(&self.range_of_point, f32::NAN);
        let voted: Vec<(u16, f32)> = (0..self.pixel_of_point.len())
            .into_par_iter()
            .map_init(
                || {
                    (
                        Vec::with_capacity(vote.window * vote.window),
                        Vec::with_capacity(vote.k),
                    )
                },
                |(nearest, tally), i| self.vote_one(i, &pixel_range, class, score, vote, nearest, tally),
            )
            .collect();
        voted.into_iter().unzip()
    }

    /// The vote of point `i` (class 0 for a point outside the image).
    #[allow(clippy::too_many_arguments)]
    fn vote_one(
        &self,
        i: usize,
        pixel_range: &[f32],
        class: &[u16],
        score: &[f32],
        vote: Vote,
        nearest: &mut Vec<u64>,
        tally: &mut Vec<(u16, u32, f32)>,
    ) -> (u16, f32) {
        let (rows, cols) = (self.view.rows as isize, self.view.cols as isize);
        let half = (vote.window / 2) as isize;
        let p = self.pixel_of_point[i];
        if p == NONE {
            return (0, 0.0);
        }
        let (row, col) = ((p as isize) / cols, (p as isize) % cols);
        let r = self.range_of_point[i];
        nearest.clear();
        for rr in (row - half).max(0)..=(row + half).min(rows - 1) {
            for dc in -half..=half {
                let c = col + dc;
                let c = if self.view.wraps() {
                    c.rem_euclid(cols)
                } else if (0..cols).contains(&c) {
                    c
                } else {
                    continue;
                };
                let q = (rr * cols + c) as usize;
                let d = (pixel_range[q] - r).abs();
                if d <= vote.cutoff {
                    // (range difference, pixel) as one integer: a non-negative
                    // float orders like its bits, so one compare orders both.
                    nearest.push((d.to_bits() as u64) << 32 | q as u64);
                }
            }
        }
        // The k nearest: a selection, then a sort of those k only.
        if vote.k > 0 && nearest.len() > vote.k {
            nearest.select_nth_unstable(vote.k - 1);
        }
        nearest.truncate(vote.k);
        nearest.sort_unstable();
        if nearest.is_empty() {
            return (class[p as usize], score[p as usize]);
        }
        tally.clear();
        for q in nearest.iter().map(|&key| key as u32 as usize) {
            match tally.iter_mut().find(|t| t.0 == class[q]) {
                Some(t) => {
                    t.1 += 1;
                    t.2 = t.2.max(score[q]);
                }
                None => tally.push((class[q], 1, score[q])),
            }
        }
        // First entry among the most voted: the class of the nearest pixel wins ties.
        let best = tally.iter().fold(tally[0], |b, t| if t.1 > b.1 { *t } else { b });
        (best.0, best.2)
    }
}

/// The k-nearest vote of [`RangeImage::labels_to_points`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Vote {
    /// Voters per point.
    pub k: usize,
    /// Side of the image window searched, pixels (odd).
    pub window: usize,
    /// Largest range difference of a voter, metres.
    pub cutoff: f32,
}

impl Default for Vote {
    /// RangeNet++'s post-processing settings: 5 voters in a 5 × 5 window within 1 m.
    fn default() -> Self {
        Self {
            k: 5,
            window: 5,
            cutoff: 1.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cloud(points: &[[f32; 3]], ring: Option<Vec<u16>>) -> PointCloud {
        let mut c = PointCloud::with_capacity(points.len());
        for p in points {
            c.push(p[0], p[1], p[2], 0.5);
        }
        c.ring = ring;
        c
    }

    const VIEW: RangeView = RangeView {
        rows: 4,
        cols: 8,
        fov_up_deg: 10.0,
        fov_down_deg: -30.0,
        azimuth_span_deg: 360.0,
        intensity_scale: 1.0,
    };

    /// A forward-looking sensor: 90° of azimuth over 8 columns, intensity 0-200.
    const FORWARD: RangeView = RangeView {
        azimuth_span_deg: 90.0,
        intensity_scale: 0.005,
        ..VIEW
    };

    #[test]
    fn a_forward_view_spreads_its_span_over_the_columns_and_leaves_the_rest_out() {
        let at = |deg: f32| {
            let a = deg.to_radians();
            [10.0 * a.cos(), 10.0 * a.sin(), 0.0]
        };
        // Azimuth +44°, +10°, 0°, −30°, −40° and, outside the span, +60° and behind.
        let c = cloud(
            &[at(44.0), at(10.0), at(0.0), at(-30.0), at(-40.0), at(60.0), at(180.0)],
            Some(vec![0; 7]),
        );
        let image = FORWARD.project(&c, [0.0; 3]);
        // u = 0.5 − az / 90°: 0.011 → column 0, 0.389 → 3, 0.5 → 4, 0.833 → 6, 0.944 → 7.
        assert_eq!(image.pixel_of_point, vec![0, 3, 4, 6, 7, NONE, NONE]);
        assert_eq!(image.range_of_point[5], 10.0);
        let mut class = vec![0u16; FORWARD.pixels()];
        class[6] = 5;
        class[7] = 5;
        let score = vec![1.0; FORWARD.pixels()];
        // Column 0's point does not see columns 6 and 7 across the edge; points outside take 0.
        let (labels, _) = image.labels_to_points(&class, &score, Vote::default());
        assert_eq!(labels, vec![0, 0, 0, 5, 5, 0, 0]);
        // In a 360° view the same two columns are column 0's neighbours and outvote it.
        let round = VIEW.project(&cloud(&[at(175.0), at(-170.0), at(-120.0)], Some(vec![0; 3])), [0.0; 3]);
        assert_eq!(round.pixel_of_point, vec![0, 7, 6]);
        assert_eq!(round.labels_to_points(&class, &score, Vote::default()).0, vec![5, 5, 5]);
    }

    #[test]
    fn intensity_is_scaled_into_the_input() {
        let c = cloud(&[[10.0, 0.0, 0.0]], Some(vec![0]));
        let f = FORWARD.project(&c, [0.0; 3]).features(&c, None, None);
        // intensity 0.5 × 0.005, in channel 4 at column 4 of row 0
        assert_eq!(f[4 * FORWARD.pixels() + 4], 0.0025);
    }

    #[test]
    fn cards_written_before_the_span_and_scale_existed_read_as_a_spinning_sensor() {
        let old = r#"{"rows": 64, "cols": 512, "fov_up_deg": 3.0, "fov_down_deg": -25.0}"#;
        assert_eq!(serde_json::from_str::<RangeView>(old).unwrap(), RangeView::HDL64);
    }

    #[test]
    fn forward_lies_in_the_middle_column_and_rings_pick_rows() {
        // Straight ahead, straight left, behind; rings 0, 2, 3.
        let c = cloud(
            &[[10.0, 0.0, 0.0], [0.0, 10.0, 0.0], [-10.0, 0.01, 0.0]],
            Some(vec![0, 2, 3]),
        );
        let image = VIEW.project(&c, [0.0; 3]);
        // u = 0.5 (forward) → column 4; left (azimuth +90°) → u = 0.25 → column 2; behind → column 0.
        assert_eq!(image.pixel_of_point, vec![4, 2 * 8 + 2, 3 * 8]);
    }

    #[test]
    fn without_rings_the_elevation_picks_the_row() {
        // Elevation 0° lies 10/40 of the way down from +10°: row 1 of 4.
        let c = cloud(&[[10.0, 0.0, 0.0], [10.0, 0.0, -10.0]], None);
        let image = VIEW.project(&c, [0.0; 3]);
        // −45° is below the field of view: clamped to the bottom row.
        assert_eq!(image.pixel_of_point, vec![8 + 4, 3 * 8 + 4]);
    }

    #[test]
    fn the_nearest_point_wins_a_pixel_and_every_point_gets_a_label() {
        // Three points in one pixel: 10 m, 10.3 m and 20 m away; one more at 12.2 m a pixel to the side.
        let c = cloud(
            &[[10.0, 0.0, 0.0], [10.3, 0.0, 0.0], [20.0, 0.0, 0.0], [8.5, -8.7, 0.0]],
            Some(vec![1, 1, 1, 1]),
        );
        let image = VIEW.project(&c, [0.0; 3]);
        assert_eq!(image.winner[8 + 4], 0);
        assert_eq!(image.occupied(), 2);
        let mut class = vec![0u16; VIEW.pixels()];
        let mut score = vec![0f32; VIEW.pixels()];
        class[8 + 4] = 7;
        score[8 + 4] = 0.9;
        let side = image.pixel_of_point[3] as usize;
        assert_ne!(side, 8 + 4);
        class[side] = 3;
        score[side] = 0.6;
        let (labels, scores) = image.labels_to_points(&class, &score, Vote::default());
        // The 10.3 m point votes with the 10 m winner (the side pixel is 1.9 m off); the 20 m
        // point has no voter within 1 m and keeps its pixel's class.
        assert_eq!(labels, vec![7, 7, 7, 3]);
        assert_eq!(scores, vec![0.9, 0.9, 0.9, 0.6]);
        // With a 3 m cutoff the 10.3 m and 12.2 m points see both pixels: a tie, won by the nearer.
        let wide = Vote {
            cutoff: 3.0,
            ..Vote::default()
        };
        assert_eq!(image.labels_to_points(&class, &score, wide).0, vec![7, 7, 7, 3]);
    }

    #[test]
    fn features_fill_occupied_pixels_only() {
        let c = cloud(&[[10.0, 0.0, 0.0]], Some(vec![0]));
        let image = VIEW.project(&c, [0.0; 3]);
        let f = image.features(&c, Some(&[[0.0, 0.0, 1.0]]), Some(&[0.5]));
        let plane = VIEW.pixels();
        let at = |ch: usize| f[ch * plane + 4];
        assert_eq!(
            [at(0), at(1), at(3), at(4), at(7), at(8), at(9)],
            [0.2, 0.2, 0.0, 0.5, 1.0, 5.0, 1.0]
        );
        assert_eq!(f.iter().filter(|&&v| v != 0.0).count(), 6);
    }
}
