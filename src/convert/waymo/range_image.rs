//! Waymo range images to points, as the Open Dataset's own
//! `range_image_utils` computes them: per row an inclination (the calibration's
//! list, or uniform between its bounds, top row first), per column an azimuth
//! corrected by the extrinsic's yaw, range × direction, then the extrinsic into
//! the vehicle frame, then, for the top LiDAR, each pixel's own vehicle pose
//! (the sweep takes 0.1 s while the car moves) and back into the vehicle frame
//! of the frame's time.

use nalgebra::{Isometry3, Matrix4, Point3, Rotation3, Translation3, UnitQuaternion, Vector3};
use prost::Message;
use rayon::prelude::*;

use super::proto::{LaserCalibration, MatrixInt32, MatrixShape, Transform};
use crate::error::{Error, Result};

/// The largest matrix a compressed range image may inflate to (the top
/// LiDAR's is 64 × 2650 × 6 floats, 4 MB): a hostile stream cannot ask for more.
const INFLATED_LIMIT: u64 = 256 << 20;

/// A row-major `[rows, cols, channels]` matrix.
#[derive(Debug, Clone, PartialEq)]
pub struct Image<T> {
    /// Rows (beams).
    pub rows: usize,
    /// Columns (azimuth steps).
    pub cols: usize,
    /// Values per pixel.
    pub channels: usize,
    /// `rows × cols × channels` values.
    pub data: Vec<T>,
}

impl<T: Copy> Image<T> {
    /// Channel `c` of pixel (`row`, `col`).
    pub fn at(&self, row: usize, col: usize, c: usize) -> T {
        self.data[(row * self.cols + col) * self.channels + c]
    }
}

/// Inflate a zlib stream, refusing to grow past [`INFLATED_LIMIT`].
fn inflate(bytes: &[u8], what: &str) -> Result<Vec<u8>> {
    let mut z = zlib_rs::Inflate::new(true, 15);
    // Range images deflate about 3:1; sizing for that spares most regrowth copies.
    let mut out: Vec<u8> = Vec::with_capacity((bytes.len() * 4).clamp(64, INFLATED_LIMIT as usize));
    loop {
        if out.len() == out.capacity() {
            if out.len() as u64 >= INFLATED_LIMIT {
                return Err(Error::Decode(format!(
                    "{what}: inflates to more than {INFLATED_LIMIT} bytes"
                )));
            }
            out.reserve(out.len().min(INFLATED_LIMIT as usize - out.len()));
        }
        let (read, wrote) = (z.total_in(), z.total_out());
        let status = z
            .decompress_uninit(
                &bytes[read as usize..],
                out.spare_capacity_mut(),
                zlib_rs::InflateFlush::NoFlush,
            )
            .map_err(|e| Error::Decode(format!("{what}: not a zlib stream ({})", e.as_str())))?;
        // SAFETY: the inflater initialised the `total_out` growth it reports, within the spare capacity.
        unsafe { out.set_len(out.len() + (z.total_out() - wrote) as usize) };
        match status {
            zlib_rs::Status::StreamEnd => return Ok(out),
            _ if z.total_in() == read && z.total_out() == wrote && out.len() < out.capacity() => {
                return Err(Error::Decode(format!("{what}: not a zlib stream (it ends early)")));
            }
            _ => {}
        }
    }
}

fn shape_of(shape: Option<&MatrixShape>, len: usize, channels: usize, what: &str) -> Result<(usize, usize)> {
    let dims = shape.map_or(&[][..], |s| &s.dims[..]);
    let [rows, cols, c] = dims else {
        return Err(Error::Decode(format!(
            "{what}: shape {dims:?}, expected [rows, cols, {channels}]"
        )));
    };
    let (rows, cols, c) = (*rows, *cols, *c);
    if rows < 0 || cols < 0 || c as usize != channels {
        return Err(Error::Decode(format!(
            "{what}: shape {dims:?}, expected [rows, cols, {channels}]"
        )));
    }
    let (rows, cols) = (rows as usize, cols as usize);
    if rows.checked_mul(cols).and_then(|p| p.checked_mul(channels)) != Some(len) {
        return Err(Error::Decode(format!(
            "{what}: shape {dims:?} holds {} values, the data {len}",
            rows * cols * channels
        )));
    }
    Ok((rows, cols))
}

/// An image from a matrix's values and shape, the two checked against each other.
fn image<T>(data: Vec<T>, shape: Option<&MatrixShape>, channels: usize, what: &str) -> Result<Image<T>> {
    let (rows, cols) = shape_of(shape, data.len(), channels, what)?;
    Ok(Image {
        rows,
        cols,
        channels,
        data,
    })
}

/// A serialised `MatrixFloat`'s values and shape. Upstream packs the values
/// (`[packed = true]`), so they are one run of little-endian floats, read in
/// one pass here rather than one prost call per value (an eighth of a frame's
/// conversion time); unpacked values, which the wire format allows, are read too.
fn decode_matrix_float(mut buf: &[u8]) -> std::result::Result<(Vec<f32>, Option<MatrixShape>), String> {
    use prost::encoding::{decode_key, decode_varint, skip_field, DecodeContext, WireType};
    fn delimited<'a>(buf: &mut &'a [u8]) -> std::result::Result<&'a [u8], String> {
        let len = decode_varint(buf).map_err(|e| e.to_string())?;
        let len = usize::try_from(len).ok().filter(|&l| l <= buf.len());
        let (field, rest) = buf.split_at(len.ok_or("a field runs past the message's end")?);
        *buf = rest;
        Ok(field)
    }
    let (mut data, mut shape) = (Vec::new(), None::<MatrixShape>);
    while !buf.is_empty() {
        let (tag, wire) = decode_key(&mut buf).map_err(|e| e.to_string())?;
        match (tag, wire) {
            (1, WireType::LengthDelimited) => {
                let packed = delimited(&mut buf)?;
                if packed.len() % 4 != 0 {
                    return Err(format!("{} bytes of packed floats", packed.len()));
                }
                data.reserve(packed.len() / 4);
                data.extend(
                    packed
                        .chunks_exact(4)
                        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]])),
                );
            }
            (1, WireType::ThirtyTwoBit) => {
                let (value, rest) = buf
                    .split_first_chunk::<4>()
                    .ok_or("a float runs past the message's end")?;
                data.push(f32::from_le_bytes(*value));
                buf = rest;
            }
            (2, WireType::LengthDelimited) => {
                let field = delimited(&mut buf)?;
                shape.get_or_insert_default().merge(field).map_err(|e| e.to_string())?;
            }
            _ => skip_field(wire, tag, &mut buf, DecodeContext::default()).map_err(|e| e.to_string())?,
        }
    }
    Ok((data, shape))
}

/// A zlib-compressed `MatrixFloat` of `channels` per pixel.
pub fn float_image(bytes: &[u8], channels: usize, what: &str) -> Result<Image<f32>> {
    let (data, shape) = decode_matrix_float(&inflate(bytes, what)?)
        .map_err(|e| Error::Decode(format!("{what}: not a MatrixFloat ({e})")))?;
    image(data, shape.as_ref(), channels, what)
}

/// A zlib-compressed `MatrixInt32` of `channels` per pixel.
pub fn int_image(bytes: &[u8], channels: usize, what: &str) -> Result<Image<i32>> {
    let m = MatrixInt32::decode(&inflate(bytes, what)?[..])
        .map_err(|e| Error::Decode(format!("{what}: not a MatrixInt32 ({e})")))?;
    image(m.data, m.shape.as_ref(), channels, what)
}

/// A `Transform`'s 4×4 row-major matrix as a rigid transform.
pub fn isometry(t: &Transform, what: &str) -> Result<Isometry3<f64>> {
    if t.transform.len() != 16 || t.transform.iter().any(|v| !v.is_finite()) {
        return Err(Error::Decode(format!(
            "{what}: {} values, expected a finite 4×4 matrix",
            t.transform.len()
        )));
    }
    let m = Matrix4::from_row_slice(&t.transform);
    let rotation = Rotation3::from_matrix(&m.fixed_view::<3, 3>(0, 0).into_owned());
    Ok(Isometry3::from_parts(
        Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]),
        UnitQuaternion::from_rotation_matrix(&rotation),
    ))
}

/// How one LiDAR's pixels map to directions.
#[derive(Debug, Clone, PartialEq)]
pub struct LaserGeometry {
    /// Inclination of each row, radians, row 0 the highest.
    pub inclinations: Vec<f64>,
    /// The LiDAR in the vehicle frame.
    pub extrinsic: Isometry3<f64>,
    /// The extrinsic's yaw, taken off every column's azimuth.
    pub azimuth_correction: f64,
}

impl LaserGeometry {
    /// From the calibration, for an image of `rows` rows.
    pub fn new(c: &LaserCalibration, rows: usize) -> Result<Self> {
        let extrinsic_m = c
            .extrinsic
            .as_ref()
            .ok_or_else(|| Error::Decode("laser calibration without an extrinsic".into()))?;
        let extrinsic = isometry(extrinsic_m, "laser extrinsic")?;
        let m = &extrinsic_m.transform;
        let azimuth_correction = m[4].atan2(m[0]);
        let mut inclinations = if c.beam_inclinations.is_empty() {
            let (lo, hi) = (
                c.beam_inclination_min.unwrap_or(0.0),
                c.beam_inclination_max.unwrap_or(0.0),
            );
            (0..rows)
                .map(|r| lo + (hi - lo) * (r as f64 + 0.5) / rows as f64)
                .collect::<Vec<_>>()
        } else {
            c.beam_inclinations.clone()
        };
        if inclinations.len() != rows {
            return Err(Error::Decode(format!(
                "laser calibration has {} beam inclinations for a {rows}-row range image",
                inclinations.len()
            )));
        }
        // Calibrations list the bottom beam first; images put the top row first.
        inclinations.reverse();
        Ok(Self {
            inclinations,
            extrinsic,
            azimuth_correction,
        })
    }

    /// Azimuth of column `col` of `cols`, radians, in the LiDAR's frame.
    pub fn azimuth(&self, col: usize, cols: usize) -> f64 {
        let ratio = (cols as f64 - col as f64 - 0.5) / cols as f64;
        (ratio * 2.0 - 1.0) * std::f64::consts::PI - self.azimuth_correction
    }
}

/// One point of a range image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PixelPoint {
    /// In the vehicle frame at the frame's time, metres.
    pub position: [f32; 3],
    /// Intensity as recorded.
    pub intensity: f32,
    /// Pulse elongation.
    pub elongation: f32,
    /// Whether it lies in a no-label zone.
    pub in_no_label_zone: bool,
    /// Its row (beam) and column.
    pub row: u16,
    /// Its column.
    pub col: u16,
}

/// Each pixel's point moved from the vehicle's pose when it was fired into
/// the vehicle's pose at the frame's time.
struct MotionCompensation<'a> {
    pose: &'a Image<f32>,
    to_frame: &'a Isometry3<f64>,
    /// Per column: its top pixel's pose and transform. A column fires at one
    /// instant, so its pixels share a pose; a pixel whose pose differs gets its own.
    columns: Vec<([f32; 6], Isometry3<f64>)>,
}

impl<'a> MotionCompensation<'a> {
    fn new(pose: &'a Image<f32>, to_frame: &'a Isometry3<f64>) -> Self {
        let columns = (0..pose.cols)
            .into_par_iter()
            .map(|col| {
                let v = Self::pose_at(pose, 0, col);
                (v, Self::transform(v, to_frame))
            })
            .collect();
        Self {
            pose,
            to_frame,
            columns,
        }
    }

    fn pose_at(pose: &Image<f32>, row: usize, col: usize) -> [f32; 6] {
        std::array::from_fn(|c| pose.at(row, col, c))
    }

    /// The pixel's pose (roll, pitch, yaw, x, y, z in the world) followed by the world into the frame's vehicle pose.
    fn transform(v: [f32; 6], to_frame: &Isometry3<f64>) -> Isometry3<f64> {
        let [roll, pitch, yaw, x, y, z] = v.map(f64::from);
        to_frame
            * Isometry3::from_parts(
                Translation3::from(Vector3::new(x, y, z)),
                UnitQuaternion::from_euler_angles(roll, pitch, yaw),
            )
    }

    fn apply(&self, row: usize, col: usize, p: &Point3<f64>) -> Point3<f64> {
        let v = Self::pose_at(self.pose, row, col);
        let (seen, transform) = &self.columns[col];
        if *seen == v {
            transform * p
        } else {
            Self::transform(v, self.to_frame) * p
        }
    }
}

/// The points of a range image (`[rows, cols, 4]`: range, intensity,
/// elongation, no-label zone), pixels with a positive range, row by row.
/// `pixel_pose` (`[rows, cols, 6]`: roll, pitch, yaw, x, y, z of the vehicle in
/// the world) and `frame_pose` (the vehicle in the world at the frame's time)
/// together undo the vehicle's motion during the sweep.
pub fn points(
    range: &Image<f32>,
    geometry: &LaserGeometry,
    pixel_pose: Option<&Image<f32>>,
    frame_pose: Option<&Isometry3<f64>>,
) -> Result<Vec<PixelPoint>> {
    if range.channels != 4 || geometry.inclinations.len() != range.rows {
        return Err(Error::Decode(format!(
            "range image of {} rows × {} channels for a calibration of {} rows",
            range.rows,
            range.channels,
            geometry.inclinations.len()
        )));
    }
    if let Some(p) = pixel_pose {
        if (p.rows, p.cols, p.channels) != (range.rows, range.cols, 6) {
            return Err(Error::Decode(format!(
                "range image pose is {}×{}×{}, the range image {}×{}",
                p.rows, p.cols, p.channels, range.rows, range.cols
            )));
        }
    }
    if range.rows == 0 || range.cols == 0 {
        return Ok(Vec::new());
    }
    let to_frame = frame_pose.map(|p| p.inverse());
    let azimuths: Vec<(f64, f64)> = (0..range.cols)
        .map(|c| geometry.azimuth(c, range.cols).sin_cos())
        .collect();
    let compensation = pixel_pose
        .zip(to_frame.as_ref())
        .map(|(pose, to_frame)| MotionCompensation::new(pose, to_frame));
    let rows: Vec<Vec<PixelPoint>> = (0..range.rows)
        .into_par_iter()
        .map(|row| {
            let (sin_i, cos_i) = geometry.inclinations[row].sin_cos();
            let mut out = Vec::with_capacity(range.cols);
            for (col, &(sin_a, cos_a)) in azimuths.iter().enumerate() {
                let r = range.at(row, col, 0) as f64;
                if r.is_nan() || r <= 0.0 {
                    continue;
                }
                let in_sensor = Point3::new(cos_a * cos_i * r, sin_a * cos_i * r, sin_i * r);
                let mut p = geometry.extrinsic * in_sensor;
                if let Some(compensation) = &compensation {
                    p = compensation.apply(row, col, &p);
                }
                out.push(PixelPoint {
                    position: [p.x as f32, p.y as f32, p.z as f32],
                    intensity: range.at(row, col, 1),
                    elongation: range.at(row, col, 2),
                    in_no_label_zone: range.at(row, col, 3) > 0.0,
                    row: row as u16,
                    col: col as u16,
                });
            }
            out
        })
        .collect();
    Ok(rows.concat())
}

#[cfg(test)]
mod tests {
    use super::super::proto::MatrixFloat;
    use super::*;

    #[test]
    fn a_2x3_range_image_gives_the_hand_computed_points() {
        // A LiDAR 1 m ahead of and 2 m above the vehicle origin, turned 90° left
        // (its x is the vehicle's y). Inclinations listed bottom first: -0.1, +0.2.
        let extrinsic = Transform {
            transform: vec![
                0.0, -1.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 2.0, 0.0, 0.0, 0.0, 1.0,
            ],
        };
        let calibration = LaserCalibration {
            name: Some(2),
            beam_inclinations: vec![-0.1, 0.2],
            beam_inclination_min: None,
            beam_inclination_max: None,
            extrinsic: Some(extrinsic),
        };
        let g = LaserGeometry::new(&calibration, 2).unwrap();
        assert_eq!(g.inclinations, [0.2, -0.1], "top row first");
        assert!((g.azimuth_correction - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        // Column azimuths before the correction: (ratio·2 − 1)·π with ratio (3 − c − 0.5)/3:
        // 2π/3, 0, −2π/3; after it, each minus π/2.
        let pi = std::f64::consts::PI;
        for (c, want) in [
            (0, 2.0 * pi / 3.0 - pi / 2.0),
            (1, -pi / 2.0),
            (2, -2.0 * pi / 3.0 - pi / 2.0),
        ] {
            assert!((g.azimuth(c, 3) - want).abs() < 1e-12, "column {c}");
        }
        // Ranges: row 0 (incl 0.2): 10, 0 (no return), 5; row 1 (incl -0.1): 0, 8, 0.
        let range = Image {
            rows: 2,
            cols: 3,
            channels: 4,
            data: vec![
                10.0, 0.5, 0.1, 0.0, 0.0, 0.0, 0.0, 0.0, 5.0, 0.25, 0.0, 1.0, //
                0.0, 0.0, 0.0, 0.0, 8.0, 0.75, 0.2, 0.0, 0.0, 0.0, 0.0, 0.0,
            ],
        };
        let pts = points(&range, &g, None, None).unwrap();
        assert_eq!(pts.len(), 3);
        let expect = |r: f64, incl: f64, az: f64| {
            // In the sensor frame, then the extrinsic: vehicle (x, y, z) = (1 − y_s, x_s, 2 + z_s).
            let (xs, ys, zs) = (az.cos() * incl.cos() * r, az.sin() * incl.cos() * r, incl.sin() * r);
            [(1.0 - ys) as f32, xs as f32, (2.0 + zs) as f32]
        };
        let close = |a: [f32; 3], b: [f32; 3]| a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-5);
        assert!(
            close(pts[0].position, expect(10.0, 0.2, g.azimuth(0, 3))),
            "{:?}",
            pts[0]
        );
        assert!(
            close(pts[1].position, expect(5.0, 0.2, g.azimuth(2, 3))),
            "{:?}",
            pts[1]
        );
        assert!(close(pts[2].position, expect(8.0, -0.1, -pi / 2.0)), "{:?}", pts[2]);
        // Column 1 looks along the sensor's azimuth 0 − π/2, its −y: the vehicle's +x, 1 m ahead of the origin.
        assert!((pts[2].position[0] - (1.0 + 8.0 * 0.1f64.cos()) as f32).abs() < 1e-5);
        assert!(pts[2].position[1].abs() < 1e-5);
        assert_eq!(
            (pts[1].intensity, pts[1].in_no_label_zone, pts[2].row, pts[2].col),
            (0.25, true, 1, 1)
        );
    }

    #[test]
    fn a_pixels_own_pose_moves_its_point_into_the_frames_vehicle_pose() {
        // One pixel straight ahead at 10 m. While it was fired the vehicle stood at (2, 0, 0) in the
        // world, turned 90° left; at the frame's time it stands at (1, 0, 0), not turned.
        let identity = Transform {
            transform: vec![
                1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
            ],
        };
        let calibration = LaserCalibration {
            name: Some(1),
            beam_inclinations: vec![0.0],
            beam_inclination_min: None,
            beam_inclination_max: None,
            extrinsic: Some(identity),
        };
        let g = LaserGeometry::new(&calibration, 1).unwrap();
        let range = Image {
            rows: 1,
            cols: 1,
            channels: 4,
            data: vec![10.0, 1.0, 0.0, 0.0],
        };
        let pose = Image {
            rows: 1,
            cols: 1,
            channels: 6,
            data: vec![0.0, 0.0, std::f32::consts::FRAC_PI_2, 2.0, 0.0, 0.0],
        };
        let frame = Isometry3::translation(1.0, 0.0, 0.0);
        let p = points(&range, &g, Some(&pose), Some(&frame)).unwrap()[0].position;
        // In the world: (2, 0, 0) + Rz(90°)·(10, 0, 0) = (2, 10, 0); in the frame's vehicle pose: (1, 10, 0).
        assert!(
            (p[0] - 1.0).abs() < 1e-5 && (p[1] - 10.0).abs() < 1e-5 && p[2].abs() < 1e-5,
            "{p:?}"
        );
        // Without the poses, the point stays where the LiDAR saw it.
        assert_eq!(points(&range, &g, None, None).unwrap()[0].position, [10.0, 0.0, 0.0]);
    }

    #[test]
    fn a_pixel_whose_pose_differs_from_its_columns_top_pixel_uses_its_own() {
        // Two rows, both straight ahead at 10 m (inclination 0). The top pixel was fired with the
        // vehicle at the world's origin, the bottom one with it 3 m along y; the frame's pose is the origin.
        let calibration = LaserCalibration {
            name: Some(1),
            beam_inclinations: vec![0.0, 0.0],
            beam_inclination_min: None,
            beam_inclination_max: None,
            extrinsic: Some(Transform {
                transform: vec![
                    1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
                ],
            }),
        };
        let g = LaserGeometry::new(&calibration, 2).unwrap();
        let range = Image {
            rows: 2,
            cols: 1,
            channels: 4,
            data: vec![10.0, 1.0, 0.0, 0.0, 10.0, 1.0, 0.0, 0.0],
        };
        let pose = Image {
            rows: 2,
            cols: 1,
            channels: 6,
            data: vec![0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 3.0, 0.0],
        };
        let got = points(&range, &g, Some(&pose), Some(&Isometry3::identity())).unwrap();
        assert_eq!(got.len(), 2);
        let close = |p: [f32; 3], q: [f32; 3]| p.iter().zip(q).all(|(a, b)| (a - b).abs() < 1e-5);
        assert!(close(got[0].position, [10.0, 0.0, 0.0]), "{:?}", got[0]);
        assert!(close(got[1].position, [10.0, 3.0, 0.0]), "{:?}", got[1]);
    }

    /// `MatrixFloat` as a writer that does not pack its values puts it on the wire.
    #[derive(Clone, PartialEq, prost::Message)]
    struct UnpackedMatrixFloat {
        #[prost(float, repeated, packed = "false", tag = "1")]
        data: Vec<f32>,
        #[prost(message, optional, tag = "2")]
        shape: Option<MatrixShape>,
    }

    #[test]
    fn packed_and_unpacked_values_decode_as_prost_reads_them() {
        let data = vec![1.5, -0.0, f32::MAX, f32::MIN_POSITIVE, 7.25, 1e-3];
        let shape = Some(MatrixShape { dims: vec![1, 2, 3] });
        let packed = MatrixFloat {
            data: data.clone(),
            shape: shape.clone(),
        }
        .encode_to_vec();
        let unpacked = UnpackedMatrixFloat {
            data: data.clone(),
            shape: shape.clone(),
        }
        .encode_to_vec();
        assert_ne!(packed, unpacked);
        for wire in [&packed, &unpacked] {
            let (got, got_shape) = decode_matrix_float(wire).unwrap();
            assert_eq!(
                got.iter().map(|v| v.to_bits()).collect::<Vec<_>>(),
                data.iter().map(|v| v.to_bits()).collect::<Vec<_>>()
            );
            assert_eq!(got_shape, shape);
            assert_eq!(MatrixFloat::decode(&wire[..]).unwrap().data, got);
        }
        // A packed run split in two (the wire allows it) is one list of values.
        let mut split = MatrixFloat {
            data: data[..2].to_vec(),
            shape: None,
        }
        .encode_to_vec();
        split.extend(
            MatrixFloat {
                data: data[2..].to_vec(),
                shape: shape.clone(),
            }
            .encode_to_vec(),
        );
        assert_eq!(decode_matrix_float(&split).unwrap(), (data.clone(), shape));
        // A field running past the end and a packed run of 5 bytes are errors, not panics.
        assert!(decode_matrix_float(&packed[..packed.len() - 3]).is_err());
        assert!(decode_matrix_float(&[0x0a, 5, 0, 0, 0, 0, 0])
            .unwrap_err()
            .contains("5 bytes"));
    }

    #[test]
    fn uniform_inclinations_are_cell_centres_between_the_bounds() {
        let calibration = LaserCalibration {
            name: Some(2),
            beam_inclinations: vec![],
            beam_inclination_min: Some(-0.4),
            beam_inclination_max: Some(0.4),
            extrinsic: Some(Transform {
                transform: vec![
                    1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0,
                ],
            }),
        };
        let g = LaserGeometry::new(&calibration, 4).unwrap();
        let want = [0.3, 0.1, -0.1, -0.3];
        assert!(
            g.inclinations.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-12),
            "{:?}",
            g.inclinations
        );
    }

    #[test]
    fn bad_streams_and_shapes_are_errors() {
        assert!(float_image(b"not zlib", 4, "ri")
            .unwrap_err()
            .to_string()
            .contains("ri: not a zlib stream"));
        let m = MatrixFloat {
            data: vec![0.0; 10],
            shape: Some(MatrixShape { dims: vec![2, 3, 4] }),
        };
        let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::fast());
        std::io::Write::write_all(&mut z, &m.encode_to_vec()).unwrap();
        let stream = z.finish().unwrap();
        let e = float_image(&stream, 4, "ri").unwrap_err().to_string();
        assert!(e.contains("holds 24 values, the data 10"), "{e}");
        // A stream cut short is an error, at any length.
        for cut in 0..stream.len() {
            let e = float_image(&stream[..cut], 4, "ri").unwrap_err().to_string();
            assert!(e.contains("ri: not a zlib stream"), "cut at {cut}: {e}");
        }
    }
}
