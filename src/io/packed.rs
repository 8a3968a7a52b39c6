//! Packed point buffers (PointCloud2 `data`, foxglove.PointCloud `data`):
//! decoding by field name and type into the frame's columns, and encoding the
//! labelled cloud lidarflow writes back.

use super::scalar::Scalar;
use crate::error::{Error, Result};
use crate::frame::{Frame, InputLayout, PointCloud};

/// One field of a packed point.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PackedField {
    /// Field name (`x`, `intensity`, ...).
    pub name: String,
    /// Byte offset within a point.
    pub offset: usize,
    /// Numeric type.
    pub scalar: Scalar,
    /// Elements (1 for scalars).
    pub count: usize,
}

/// A packed buffer and how to read it. Foxglove clouds are one row.
#[derive(Debug, Clone)]
pub struct Packed<'a> {
    /// The fields.
    pub fields: Vec<PackedField>,
    /// Bytes per point.
    pub point_step: usize,
    /// Bytes per row (≥ `width × point_step`).
    pub row_step: usize,
    /// Points per row.
    pub width: usize,
    /// Rows (> 1 for organised clouds).
    pub height: usize,
    /// Whether multi-byte values are big-endian.
    pub big_endian: bool,
    /// The buffer.
    pub data: &'a [u8],
}

/// A decoded cloud: the finite points, the map back to the input, and any
/// label columns (`semantic`, `instance`, `cluster`) that were asked for.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct DecodedCloud {
    /// Finite points.
    pub points: PointCloud,
    /// Working index → input index, and the dropped points' values.
    pub layout: InputLayout,
    /// Requested integer columns by name, aligned with `points`.
    pub labels: Vec<(String, Vec<u32>)>,
}

/// Which input points become working points.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DecodeOptions {
    /// Keep points at exactly (0, 0, 0). Many drivers (Ouster, some Velodyne and
    /// Livox setups) publish a beam that got no return as the origin; by default
    /// such points are treated like NaN ones: kept in the input layout, so every
    /// input point is still written, but out of the working cloud.
    pub keep_no_returns: bool,
}

/// Names under which intensity is recorded.
const INTENSITY: &[&str] = &["intensity", "i", "reflectance", "reflectivity"];
/// Names under which per-point time is recorded.
const TIME: &[&str] = &["t", "time", "timestamp", "time_offset"];

macro_rules! read_as {
    ($ty:ty, $bytes:expr, $big:expr) => {{
        let b = $bytes;
        if $big {
            <$ty>::from_be_bytes(b.try_into().unwrap())
        } else {
            <$ty>::from_le_bytes(b.try_into().unwrap())
        }
    }};
}

impl Packed<'_> {
    /// Check the geometry of the buffer and the fields against it.
    pub fn validate(&self) -> Result<()> {
        let points = self
            .width
            .checked_mul(self.height)
            .ok_or_else(|| Error::Decode("width × height overflows".into()))?;
        if points > 0 && self.point_step == 0 {
            return Err(Error::Decode("point_step is 0".into()));
        }
        for f in &self.fields {
            let end = f.offset.saturating_add(f.scalar.size().saturating_mul(f.count));
            if f.count > 0 && end > self.point_step {
                return Err(Error::Decode(format!(
                    "field '{}' ({:?} × {} at offset {}) does not fit in point_step {}",
                    f.name, f.scalar, f.count, f.offset, self.point_step
                )));
            }
        }
        let row_bytes = self.width.saturating_mul(self.point_step);
        if self.row_step < row_bytes {
            return Err(Error::Decode(format!(
                "row_step {} is smaller than width {} × point_step {}",
                self.row_step, self.width, self.point_step
            )));
        }
        let expected = self.row_step.saturating_mul(self.height);
        if self.data.len() != expected {
            return Err(Error::Decode(format!(
                "data is {} bytes but height {} × row_step {} = {} (width {}, point_step {})",
                self.data.len(),
                self.height,
                self.row_step,
                expected,
                self.width,
                self.point_step
            )));
        }
        Ok(())
    }

    fn field(&self, names: &[&str]) -> Option<&PackedField> {
        names
            .iter()
            .find_map(|n| self.fields.iter().find(|f| f.name == *n && f.count >= 1))
    }

    fn field_names(&self) -> String {
        self.fields
            .iter()
            .map(|f| f.name.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// Visit the bytes of every point, row by row, in input order.
    fn for_each_point(&self, mut f: impl FnMut(&[u8])) {
        let row_bytes = self.width * self.point_step;
        for r in 0..self.height {
            let row = &self.data[r * self.row_step..r * self.row_step + row_bytes];
            for p in row.chunks_exact(self.point_step) {
                f(p);
            }
        }
    }

    /// One field of every point as f32.
    fn column_f32(&self, field: &PackedField, out: &mut Vec<f32>) {
        let (o, big) = (field.offset, self.big_endian);
        macro_rules! run {
            ($ty:ty, $n:expr) => {
                self.for_each_point(|p| out.push(read_as!($ty, &p[o..o + $n], big) as f32))
            };
        }
        match field.scalar {
            Scalar::F32 => run!(f32, 4),
            Scalar::F64 => run!(f64, 8),
            Scalar::U8 => self.for_each_point(|p| out.push(p[o] as f32)),
            Scalar::I8 => self.for_each_point(|p| out.push(p[o] as i8 as f32)),
            Scalar::U16 => run!(u16, 2),
            Scalar::I16 => run!(i16, 2),
            Scalar::U32 => run!(u32, 4),
            Scalar::I32 => run!(i32, 4),
        }
    }

    /// One field of every point as f64 (per-point time needs the precision).
    fn column_f64(&self, field: &PackedField) -> Vec<f64> {
        let mut out = Vec::with_capacity(self.width * self.height);
        let (o, big) = (field.offset, self.big_endian);
        macro_rules! run {
            ($ty:ty, $n:expr) => {
                self.for_each_point(|p| out.push(read_as!($ty, &p[o..o + $n], big) as f64))
            };
        }
        match field.scalar {
            Scalar::F32 => run!(f32, 4),
            Scalar::F64 => run!(f64, 8),
            Scalar::U8 => self.for_each_point(|p| out.push(p[o] as f64)),
            Scalar::I8 => self.for_each_point(|p| out.push(p[o] as i8 as f64)),
            Scalar::U16 => run!(u16, 2),
            Scalar::I16 => run!(i16, 2),
            Scalar::U32 => run!(u32, 4),
            Scalar::I32 => run!(i32, 4),
        }
        out
    }

    /// One integer field of every point as u32 (negative values clamp to 0).
    fn column_u32(&self, field: &PackedField) -> Vec<u32> {
        self.column_f64(field).into_iter().map(|v| v.max(0.0) as u32).collect()
    }

    /// The raw 4 bytes of a 4-byte field as u32 bits (packed colours).
    fn column_bits(&self, field: &PackedField) -> Vec<u32> {
        let mut out = Vec::with_capacity(self.width * self.height);
        let (o, big) = (field.offset, self.big_endian);
        self.for_each_point(|p| out.push(read_as!(u32, &p[o..o + 4], big)));
        out
    }

    /// Decode into columns, dropping non-finite points and no-return points at
    /// the origin (kept in the index map).
    pub fn decode(&self, label_fields: &[&str]) -> Result<DecodedCloud> {
        self.decode_with(label_fields, DecodeOptions::default())
    }

    /// Decode into columns, dropping non-finite points and, unless `options`
    /// keep them, no-return points at the origin (kept in the index map).
    pub fn decode_with(&self, label_fields: &[&str], options: DecodeOptions) -> Result<DecodedCloud> {
        self.validate()?;
        let [fx, fy, fz] = ["x", "y", "z"].map(|n| self.field(&[n]));
        let (Some(fx), Some(fy), Some(fz)) = (fx, fy, fz) else {
            return Err(Error::Decode(format!(
                "x, y and z are required; the fields are: {}",
                self.field_names()
            )));
        };
        let n = self.width * self.height;
        let mut cloud = PointCloud::with_capacity(n);
        self.column_f32(fx, &mut cloud.x);
        self.column_f32(fy, &mut cloud.y);
        self.column_f32(fz, &mut cloud.z);
        match self.field(INTENSITY) {
            Some(f) => self.column_f32(f, &mut cloud.intensity),
            None => cloud.intensity.resize(n, 0.0),
        }
        cloud.ring = self
            .field(&["ring"])
            .map(|f| self.column_u32(f).into_iter().map(|r| r as u16).collect());
        cloud.time = self.field(TIME).map(|f| {
            let t = self.column_f64(f);
            // Integer stamps are nanoseconds; floats are seconds. Stored relative to the earliest point.
            let scale = if f.scalar.is_integer() { 1e-9 } else { 1.0 };
            let t0 = t.iter().copied().fold(f64::INFINITY, f64::min);
            t.iter().map(|&v| ((v - t0) * scale) as f32).collect()
        });
        cloud.rgba = self.field(&["rgb", "rgba"]).filter(|f| f.scalar.size() == 4).map(|f| {
            let bits = self.column_bits(f);
            if f.name == "rgb" {
                bits.into_iter().map(|v| (v << 8) | 0xff).collect()
            } else {
                bits.into_iter().map(|v| v.rotate_left(8)).collect() // ARGB -> RGBA
            }
        });
        cloud.elongation = self
            .field(&["elongation"])
            .map(|f| self.column_f64(f).into_iter().map(|v| v as f32).collect());
        let mut labels: Vec<(String, Vec<u32>)> = label_fields
            .iter()
            .filter_map(|name| self.field(&[name]).map(|f| (name.to_string(), self.column_u32(f))))
            .collect();

        let finite = |i: usize| {
            let (x, y, z) = (cloud.x[i], cloud.y[i], cloud.z[i]);
            x.is_finite()
                && y.is_finite()
                && z.is_finite()
                && (options.keep_no_returns || x != 0.0 || y != 0.0 || z != 0.0)
        };
        let mut layout = InputLayout::identity(n);
        if !(0..n).all(finite) {
            let kept: Vec<u32> = (0..n).filter(|&i| finite(i)).map(|i| i as u32).collect();
            layout.dropped = (0..n)
                .filter(|&i| !finite(i))
                .map(|i| [cloud.x[i], cloud.y[i], cloud.z[i], cloud.intensity[i]])
                .collect();
            let keep = |v: &mut Vec<f32>| *v = kept.iter().map(|&i| v[i as usize]).collect();
            keep(&mut cloud.x);
            keep(&mut cloud.y);
            keep(&mut cloud.z);
            keep(&mut cloud.intensity);
            if let Some(t) = cloud.time.as_mut() {
                keep(t);
            }
            if let Some(e) = cloud.elongation.as_mut() {
                keep(e);
            }
            if let Some(r) = cloud.ring.as_mut() {
                *r = kept.iter().map(|&i| r[i as usize]).collect();
            }
            if let Some(c) = cloud.rgba.as_mut() {
                *c = kept.iter().map(|&i| c[i as usize]).collect();
            }
            for (_, column) in labels.iter_mut() {
                *column = kept.iter().map(|&i| column[i as usize]).collect();
            }
            layout.kept = Some(kept);
        }
        Ok(DecodedCloud {
            points: cloud,
            layout,
            labels,
        })
    }
}

/// The fields of the labelled cloud lidarflow writes: the input's x, y, z,
/// intensity, then `instance`, `cluster` (u32) and `semantic` (u16), 2 bytes of padding.
pub fn labelled_fields() -> Vec<PackedField> {
    let f = |name: &str, offset: usize, scalar: Scalar| PackedField {
        name: name.into(),
        offset,
        scalar,
        count: 1,
    };
    vec![
        f("x", 0, Scalar::F32),
        f("y", 4, Scalar::F32),
        f("z", 8, Scalar::F32),
        f("intensity", 12, Scalar::F32),
        f("semantic", 24, Scalar::U16),
        f("instance", 16, Scalar::U32),
        f("cluster", 20, Scalar::U32),
        f("segment", 28, Scalar::U32),
        f("semantic_score", 32, Scalar::F32),
    ]
}

/// Bytes per point of the labelled cloud.
pub const LABELLED_POINT_STEP: usize = 36;

/// Where the labels of a labelled cloud come from.
#[derive(Debug, Clone, Copy)]
pub struct LabelSource<'a> {
    /// Semantic class per working point.
    pub semantic: Option<&'a [u16]>,
    /// Instance id per working point.
    pub instance: Option<&'a [u32]>,
    /// Cluster id per working point.
    pub cluster: Option<&'a [u32]>,
    /// Segment id per working point.
    pub segment: Option<&'a [u32]>,
    /// The network's probability of each working point's class.
    pub semantic_score: Option<&'a [f32]>,
}

impl<'a> LabelSource<'a> {
    /// The predictions of a frame (semantic falls back to nothing: 0).
    pub fn predictions(frame: &'a Frame) -> Self {
        let a = &frame.annotations;
        Self {
            semantic: a.semantic.as_deref(),
            instance: a.instance.as_deref(),
            cluster: a.cluster.as_deref(),
            segment: a.segment.as_deref(),
            semantic_score: a.semantic_score.as_deref(),
        }
    }
}

/// Encode a frame's labelled cloud, one point per input point, into `out`
/// (exactly `input_points × LABELLED_POINT_STEP` bytes).
pub fn encode_labelled(frame: &Frame, labels: LabelSource<'_>, out: &mut [u8]) {
    let layout = &frame.layout;
    let n = layout.input_points;
    assert_eq!(out.len(), n * LABELLED_POINT_STEP);
    let [x, y, z, intensity] = layout.input_columns(&frame.points);
    let semantic = labels.semantic.map(|s| layout.scatter(s, 0));
    let instance = labels.instance.map(|s| layout.scatter(s, 0));
    let cluster = labels.cluster.map(|s| layout.scatter(s, 0));
    let segment = labels.segment.map(|s| layout.scatter(s, 0));
    let score = labels.semantic_score.map(|s| layout.scatter(s, 0.0));
    for (i, p) in out.chunks_exact_mut(LABELLED_POINT_STEP).enumerate() {
        p[0..4].copy_from_slice(&x[i].to_le_bytes());
        p[4..8].copy_from_slice(&y[i].to_le_bytes());
        p[8..12].copy_from_slice(&z[i].to_le_bytes());
        p[12..16].copy_from_slice(&intensity[i].to_le_bytes());
        p[16..20].copy_from_slice(&instance.as_ref().map_or(0, |v| v[i]).to_le_bytes());
        p[20..24].copy_from_slice(&cluster.as_ref().map_or(0, |v| v[i]).to_le_bytes());
        p[24..26].copy_from_slice(&semantic.as_ref().map_or(0, |v| v[i]).to_le_bytes());
        p[26..28].fill(0);
        p[28..32].copy_from_slice(&segment.as_ref().map_or(0, |v| v[i]).to_le_bytes());
        p[32..36].copy_from_slice(&score.as_ref().map_or(0.0, |v| v[i]).to_le_bytes());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn field(name: &str, offset: usize, scalar: Scalar) -> PackedField {
        PackedField {
            name: name.into(),
            offset,
            scalar,
            count: 1,
        }
    }

    #[test]
    fn organised_cloud_with_row_padding_nans_and_big_endian() {
        // 2 rows × 2 points, point_step 8 (x, y, z as i16 BE + u16 intensity), row_step 20 (4 bytes of row padding).
        let fields = vec![
            field("x", 0, Scalar::I16),
            field("y", 2, Scalar::I16),
            field("z", 4, Scalar::I16),
            field("i", 6, Scalar::U16),
        ];
        let mut data = Vec::new();
        for row in 0..2i16 {
            for col in 0..2i16 {
                for v in [row * 10 + col, -col, 7, 100 + col] {
                    data.extend_from_slice(&v.to_be_bytes());
                }
            }
            data.extend_from_slice(&[0xAA; 4]);
        }
        let p = Packed {
            fields,
            point_step: 8,
            row_step: 20,
            width: 2,
            height: 2,
            big_endian: true,
            data: &data,
        };
        let d = p.decode(&[]).unwrap();
        assert_eq!(d.points.x, vec![0.0, 1.0, 10.0, 11.0]);
        assert_eq!(d.points.y, vec![0.0, -1.0, 0.0, -1.0]);
        assert_eq!(d.points.intensity, vec![100.0, 101.0, 100.0, 101.0]);
        assert_eq!(d.layout.kept, None);

        // A NaN in f32: dropped from the working cloud, kept in the map with its own bits.
        let fields = vec![
            field("x", 0, Scalar::F32),
            field("y", 4, Scalar::F32),
            field("z", 8, Scalar::F32),
        ];
        let odd_nan = f32::from_bits(0x7fc0_1234);
        let values = [
            [1.0, 2.0, 3.0],
            [odd_nan, 0.0, 0.0],
            [4.0, f32::INFINITY, 6.0],
            [7.0, 8.0, 9.0],
        ];
        let data: Vec<u8> = values.iter().flatten().flat_map(|v: &f32| v.to_le_bytes()).collect();
        let p = Packed {
            fields,
            point_step: 12,
            row_step: 48,
            width: 4,
            height: 1,
            big_endian: false,
            data: &data,
        };
        let d = p.decode(&[]).unwrap();
        assert_eq!(d.points.x, vec![1.0, 7.0]);
        assert_eq!(d.layout.kept, Some(vec![0, 3]));
        let [x, y, _, _] = d.layout.input_columns(&d.points);
        assert_eq!(x[1].to_bits(), 0x7fc0_1234);
        assert_eq!(y[2], f32::INFINITY);
        assert_eq!(x[3], 7.0);
    }

    #[test]
    fn points_at_the_origin_are_no_returns_unless_kept() {
        let fields = vec![
            field("x", 0, Scalar::F32),
            field("y", 4, Scalar::F32),
            field("z", 8, Scalar::F32),
            field("semantic", 12, Scalar::U32),
        ];
        let values: [[f32; 3]; 4] = [[1.0, 2.0, 3.0], [0.0, 0.0, 0.0], [-0.0, 0.0, 0.0], [0.0, 0.0, 4.0]];
        let mut data = Vec::new();
        for (i, v) in values.iter().enumerate() {
            data.extend(v.iter().flat_map(|c| c.to_le_bytes()));
            data.extend((i as u32 + 10).to_le_bytes());
        }
        let p = Packed {
            fields,
            point_step: 16,
            row_step: 64,
            width: 4,
            height: 1,
            big_endian: false,
            data: &data,
        };
        let d = p.decode(&["semantic"]).unwrap();
        assert_eq!(
            d.points.z,
            vec![3.0, 4.0],
            "(0, 0, 0) and (-0, 0, 0) are no-returns; (0, 0, 4) is a point"
        );
        assert_eq!(d.layout.kept, Some(vec![0, 3]));
        assert_eq!(d.layout.input_points, 4);
        assert_eq!(d.labels[0].1, vec![10, 13]);
        // The input's own bits come back for every point, the sign of -0 included.
        let [x, _, _, _] = d.layout.input_columns(&d.points);
        assert_eq!(x[2].to_bits(), (-0.0f32).to_bits());
        let kept = p.decode_with(&[], DecodeOptions { keep_no_returns: true }).unwrap();
        assert_eq!(kept.points.len(), 4);
        assert_eq!(kept.layout.kept, None);
    }

    #[test]
    fn geometry_errors_say_what_is_wrong() {
        let fields = vec![
            field("x", 0, Scalar::F32),
            field("y", 4, Scalar::F32),
            field("z", 8, Scalar::F64),
        ];
        let data = [0u8; 24];
        let p = Packed {
            fields: fields.clone(),
            point_step: 12,
            row_step: 24,
            width: 2,
            height: 1,
            big_endian: false,
            data: &data,
        };
        assert!(p
            .decode(&[])
            .unwrap_err()
            .to_string()
            .contains("does not fit in point_step 12"));
        let p = Packed {
            fields: fields[..2].to_vec(),
            point_step: 12,
            row_step: 24,
            width: 2,
            height: 1,
            big_endian: false,
            data: &data,
        };
        assert!(p
            .decode(&[])
            .unwrap_err()
            .to_string()
            .contains("x, y and z are required"));
        let p = Packed {
            fields: fields[..2].to_vec(),
            point_step: 12,
            row_step: 24,
            width: 3,
            height: 1,
            big_endian: false,
            data: &data,
        };
        assert!(p
            .decode(&[])
            .unwrap_err()
            .to_string()
            .contains("row_step 24 is smaller"));
        let p = Packed {
            fields: fields[..2].to_vec(),
            point_step: 12,
            row_step: 12,
            width: 1,
            height: 1,
            big_endian: false,
            data: &data,
        };
        assert!(p
            .decode(&[])
            .unwrap_err()
            .to_string()
            .contains("data is 24 bytes but height 1 × row_step 12"));
    }
}
