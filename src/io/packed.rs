//! Packed point buffers (PointCloud2 `data`, foxglove.PointCloud `data`):
//! decoding by field name and type into the frame's columns, and encoding the
//! labelled cloud lidarflow writes back.

use std::ops::Range;

use rayon::prelude::*;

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

/// A [`ColumnReader`] writing one field of every point into `$out`, through
/// `from_float` (an f64) for float fields and `from_int` (an i64: exact for
/// every PointCloud2 integer) for integer ones; the scalar type and byte order
/// are matched once, not per point.
macro_rules! column_reader {
    ($packed:expr, $field:expr, $out:expr, |$f:ident| $from_float:expr, |$i:ident| $from_int:expr) => {{
        let (big, o, out) = ($packed.big_endian, $field.offset, $out);
        macro_rules! run {
            ($ty:ty, $n:literal, $wide:ty, $x:ident, $e:expr) => {
                if big {
                    reader::<$n, _>(o, out, move |b| {
                        let $x = <$ty>::from_be_bytes(b) as $wide;
                        $e
                    })
                } else {
                    reader::<$n, _>(o, out, move |b| {
                        let $x = <$ty>::from_le_bytes(b) as $wide;
                        $e
                    })
                }
            };
        }
        match $field.scalar {
            Scalar::F32 => run!(f32, 4, f64, $f, $from_float),
            Scalar::F64 => run!(f64, 8, f64, $f, $from_float),
            Scalar::U8 => run!(u8, 1, i64, $i, $from_int),
            Scalar::I8 => run!(i8, 1, i64, $i, $from_int),
            Scalar::U16 => run!(u16, 2, i64, $i, $from_int),
            Scalar::I16 => run!(i16, 2, i64, $i, $from_int),
            Scalar::U32 => run!(u32, 4, i64, $i, $from_int),
            Scalar::I32 => run!(i32, 4, i64, $i, $from_int),
        }
    }};
}

/// Writes one field of a block of points into its column, block after block.
type ColumnReader<'o> = Box<dyn FnMut(std::slice::ChunksExact<'_, u8>) + Send + 'o>;

/// A reader writing `read` of the `N` bytes at `offset` of each point into
/// `out`, from its start: a loop over slices compiles tighter than `extend`.
fn reader<'o, const N: usize, T: Send + 'o>(
    offset: usize,
    out: &'o mut [T],
    read: impl Fn([u8; N]) -> T + Send + 'o,
) -> ColumnReader<'o> {
    let mut filled = 0;
    Box::new(move |points| {
        let end = filled + points.len();
        for (value, p) in out[filled..end].iter_mut().zip(points) {
            *value = read(p[offset..offset + N].try_into().expect("N bytes"));
        }
        filled = end;
    })
}

/// A reader of a field as f32.
fn f32_reader<'o>(packed: &Packed<'_>, field: &PackedField, out: &'o mut [f32]) -> ColumnReader<'o> {
    column_reader!(packed, field, out, |f| f as f32, |i| i as f32)
}

/// A reader of a field as f64 (per-point time needs the precision).
fn f64_reader<'o>(packed: &Packed<'_>, field: &PackedField, out: &'o mut [f64]) -> ColumnReader<'o> {
    column_reader!(packed, field, out, |f| f, |i| i as f64)
}

/// A reader of an integer field as u32 (negative values clamp to 0).
fn u32_reader<'o>(packed: &Packed<'_>, field: &PackedField, out: &'o mut [u32]) -> ColumnReader<'o> {
    column_reader!(packed, field, out, |f| f.max(0.0) as u32, |i| i.max(0) as u32)
}

/// A reader of the raw 4 bytes of a 4-byte field as u32 bits (packed colours).
fn bits_reader<'o>(packed: &Packed<'_>, field: &PackedField, out: &'o mut [u32]) -> ColumnReader<'o> {
    if packed.big_endian {
        reader(field.offset, out, u32::from_be_bytes)
    } else {
        reader(field.offset, out, u32::from_le_bytes)
    }
}

/// Points below which a cloud is decoded, or encoded, on one thread.
const PARALLEL_POINTS: usize = 16_384;

/// Points per block of [`Packed::read_columns`]: a block of a 36-byte layout
/// (9 KiB) stays in L1 while every column reads it.
const READ_BLOCK: usize = 256;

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

    /// Run every reader over points `range` block by block, in input order:
    /// one pass over that part of the buffer, each field read in its own tight
    /// loop (the scalar type and byte order chosen before it), where a loop per
    /// field over the whole buffer would read every cache line of it again.
    fn read_columns(&self, range: Range<usize>, readers: &mut [ColumnReader<'_>]) {
        let mut k = range.start;
        while k < range.end {
            let (row, column) = (k / self.width, k % self.width);
            let count = (self.width - column).min(range.end - k);
            let start = row * self.row_step + column * self.point_step;
            let points = &self.data[start..start + count * self.point_step];
            for block in points.chunks(READ_BLOCK * self.point_step) {
                for read in readers.iter_mut() {
                    read(block.chunks_exact(self.point_step));
                }
            }
            k += count;
        }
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
        let mut cloud = PointCloud::default();
        let intensity = self.field(INTENSITY);
        let (ring, time) = (self.field(&["ring"]), self.field(TIME));
        let rgba = self.field(&["rgb", "rgba"]).filter(|f| f.scalar.size() == 4);
        let elongation = self.field(&["elongation"]);
        // Every column at its full length (empty where the field is absent),
        // written in parts, one per thread, each part's readers into their own
        // slices of the columns.
        let sized = |present: bool| if present { n } else { 0 };
        cloud.x = vec![0.0; n];
        cloud.y = vec![0.0; n];
        cloud.z = vec![0.0; n];
        cloud.intensity = vec![0.0; n];
        let mut ring_column = vec![0u32; sized(ring.is_some())];
        let mut time_column = vec![0f64; sized(time.is_some())];
        let mut rgba_column = vec![0u32; sized(rgba.is_some())];
        let mut elongation_column = vec![0f64; sized(elongation.is_some())];
        let mut labels: Vec<(String, &PackedField, Vec<u32>)> = label_fields
            .iter()
            .filter_map(|name| self.field(&[name]).map(|f| (name.to_string(), f, vec![0; n])))
            .collect();
        {
            let part = n.div_ceil(rayon::current_num_threads()).max(PARALLEL_POINTS).max(1);
            let (mut x, mut y, mut z) = (
                cloud.x.chunks_mut(part),
                cloud.y.chunks_mut(part),
                cloud.z.chunks_mut(part),
            );
            let mut i = cloud.intensity.chunks_mut(part);
            let mut ring_parts = ring_column.chunks_mut(part);
            let mut time_parts = time_column.chunks_mut(part);
            let mut rgba_parts = rgba_column.chunks_mut(part);
            let mut elongation_parts = elongation_column.chunks_mut(part);
            let mut label_parts: Vec<_> = labels.iter_mut().map(|(_, f, c)| (*f, c.chunks_mut(part))).collect();
            fn next<'a, T>(parts: &mut std::slice::ChunksMut<'a, T>) -> &'a mut [T] {
                parts.next().expect("one slice per part")
            }
            let parts: Vec<(Range<usize>, Vec<ColumnReader<'_>>)> = (0..n.div_ceil(part))
                .map(|p| {
                    let mut readers = vec![
                        f32_reader(self, fx, next(&mut x)),
                        f32_reader(self, fy, next(&mut y)),
                        f32_reader(self, fz, next(&mut z)),
                    ];
                    let intensity_part = next(&mut i);
                    if let Some(f) = intensity {
                        readers.push(f32_reader(self, f, intensity_part));
                    }
                    if let Some(f) = ring {
                        readers.push(u32_reader(self, f, next(&mut ring_parts)));
                    }
                    if let Some(f) = time {
                        readers.push(f64_reader(self, f, next(&mut time_parts)));
                    }
                    if let Some(f) = rgba {
                        readers.push(bits_reader(self, f, next(&mut rgba_parts)));
                    }
                    if let Some(f) = elongation {
                        readers.push(f64_reader(self, f, next(&mut elongation_parts)));
                    }
                    for (f, parts) in label_parts.iter_mut() {
                        readers.push(u32_reader(self, f, next(parts)));
                    }
                    (p * part..((p + 1) * part).min(n), readers)
                })
                .collect();
            parts
                .into_par_iter()
                .for_each(|(range, mut readers)| self.read_columns(range, &mut readers));
        }
        cloud.ring = ring.map(|_| ring_column.into_iter().map(|r| r as u16).collect());
        cloud.time = time.map(|f| {
            // Integer stamps are nanoseconds; floats are seconds. Stored relative to the earliest point.
            let scale = if f.scalar.is_integer() { 1e-9 } else { 1.0 };
            let t0 = time_column.iter().copied().fold(f64::INFINITY, f64::min);
            time_column.iter().map(|&v| ((v - t0) * scale) as f32).collect()
        });
        cloud.rgba = rgba.map(|f| {
            if f.name == "rgb" {
                rgba_column.into_iter().map(|v| (v << 8) | 0xff).collect()
            } else {
                rgba_column.into_iter().map(|v| v.rotate_left(8)).collect() // ARGB -> RGBA
            }
        });
        cloud.elongation = elongation.map(|_| elongation_column.into_iter().map(|v| v as f32).collect());
        let mut labels: Vec<(String, Vec<u32>)> = labels.into_iter().map(|(name, _, column)| (name, column)).collect();

        let finite = |i: usize| kept_point(cloud.x[i], cloud.y[i], cloud.z[i], options.keep_no_returns);
        // Without short-circuits, so that the check of a whole cloud vectorises.
        let all_kept = (cloud.x.iter().zip(&cloud.y).zip(&cloud.z)).fold(true, |all, ((&x, &y), &z)| {
            all & kept_point(x, y, z, options.keep_no_returns)
        });
        let mut layout = InputLayout::identity(n);
        if !all_kept {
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

/// Whether a decoded point joins the working cloud: finite, and off the origin
/// unless no-return points are kept (`&` and `|`, not `&&`, so it vectorises).
fn kept_point(x: f32, y: f32, z: f32, keep_no_returns: bool) -> bool {
    x.is_finite() & y.is_finite() & z.is_finite() & (keep_no_returns | (x != 0.0) | (y != 0.0) | (z != 0.0))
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
    let (instance, cluster, segment) = (
        labels.instance.map(|c| layout.scatter(c, 0)),
        labels.cluster.map(|c| layout.scatter(c, 0)),
        labels.segment.map(|c| layout.scatter(c, 0)),
    );
    let semantic = labels.semantic.map(|c| layout.scatter(c, 0));
    let score = labels.semantic_score.map(|c| layout.scatter(c, 0.0));
    // Each field written in its own tight loop over a block of points small
    // enough to stay in L1: one loop over all nine columns keeps more pointers
    // live than there are registers (1.7× slower, measured on KITTI 000000).
    // Blocks in parallel: with the buffer in cache, packing is bound by the
    // core, not by memory.
    const BLOCK: usize = 256;
    let floats = [Some(&*x), Some(&*y), Some(&*z), Some(&*intensity), score.as_deref()];
    let words = [instance.as_deref(), cluster.as_deref(), segment.as_deref()];
    let blocks = out.par_chunks_mut(BLOCK * LABELLED_POINT_STEP).enumerate();
    blocks.with_min_len(PARALLEL_POINTS / BLOCK).for_each(|(b, block)| {
        let points = b * BLOCK..(b * BLOCK + BLOCK).min(n);
        for (column, offset) in floats.into_iter().zip([0, 4, 8, 12, 32]) {
            put_field(block, offset, column.map(|c| &c[points.clone()]), f32::to_le_bytes);
        }
        for (column, offset) in words.into_iter().zip([16, 20, 28]) {
            put_field(block, offset, column.map(|c| &c[points.clone()]), u32::to_le_bytes);
        }
        // u16, then 2 bytes of padding
        let semantic = semantic.as_deref().map(|c| &c[points]);
        put_field(block, 24, semantic, |v| u32::from(v).to_le_bytes());
    });
}

/// Write `values` (zeros where the frame has none) as the 4 bytes at `offset`
/// of consecutive labelled points.
fn put_field<T: Copy>(points: &mut [u8], offset: usize, values: Option<&[T]>, bytes: impl Fn(T) -> [u8; 4]) {
    let points = points.chunks_exact_mut(LABELLED_POINT_STEP);
    match values {
        Some(values) => points
            .zip(values)
            .for_each(|(p, &v)| p[offset..offset + 4].copy_from_slice(&bytes(v))),
        None => points.for_each(|p| p[offset..offset + 4].fill(0)),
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

    /// Every scalar type, both byte orders, rows with padding and rows longer
    /// than a read block (so blocks end inside rows and rows inside blocks):
    /// each decoded value against the one written for that point. Then a cloud
    /// large enough to be read in parts, on three threads, whose parts end
    /// inside rows.
    #[test]
    fn every_scalar_type_decodes_across_blocks_rows_and_parts() {
        decode_every_scalar_type(READ_BLOCK + 37, 3);
        let pool = rayon::ThreadPoolBuilder::new().num_threads(3).build().unwrap();
        let (width, height): (usize, usize) = (13_000, 4);
        let part = (width * height).div_ceil(3);
        assert!(
            part >= PARALLEL_POINTS && part % width != 0,
            "three parts, ending inside rows"
        );
        pool.install(|| decode_every_scalar_type(width, height));
    }

    fn decode_every_scalar_type(width: usize, height: usize) {
        // x f64, y f32, z i32, intensity u8, ring u16, time i16, elongation f32,
        // labels: "a" u32, "b" i8 (negative clamps to 0), "c" f64.
        let fields = vec![
            field("x", 0, Scalar::F64),
            field("y", 8, Scalar::F32),
            field("z", 12, Scalar::I32),
            field("intensity", 16, Scalar::U8),
            field("ring", 17, Scalar::U16),
            field("t", 19, Scalar::I16),
            field("elongation", 21, Scalar::F32),
            field("a", 25, Scalar::U32),
            field("b", 29, Scalar::I8),
            field("c", 30, Scalar::F64),
        ];
        let (point_step, row_step) = (38, 38 * width + 5);
        for big_endian in [false, true] {
            let mut data = Vec::new();
            for k in 0..width * height {
                let i = k as i32;
                let mut put = |bytes: &[u8]| {
                    if big_endian {
                        data.extend(bytes.iter().rev());
                    } else {
                        data.extend_from_slice(bytes);
                    }
                };
                put(&(f64::from(i) + 0.5).to_le_bytes());
                put(&(-(i as f32) - 0.25).to_le_bytes());
                put(&(i - 1000).to_le_bytes());
                put(&[(k % 251) as u8]);
                put(&((k % 64) as u16).to_le_bytes());
                put(&(((k % 20_000) as i16) - 300).to_le_bytes());
                put(&(i as f32 / 8.0).to_le_bytes());
                put(&(k as u32 * 70_001).to_le_bytes());
                put(&[((k % 200) as i16 - 100) as i8 as u8]);
                put(&(f64::from(i) * 1.5).to_le_bytes());
                if (k + 1) % width == 0 {
                    data.extend_from_slice(&[0xAA; 5]);
                }
            }
            let p = Packed {
                fields: fields.clone(),
                point_step,
                row_step,
                width,
                height,
                big_endian,
                data: &data,
            };
            let d = p.decode(&["a", "b", "c"]).unwrap();
            let n = width * height;
            assert_eq!(d.layout.kept, None, "every point is finite and off the origin");
            let c = &d.points;
            for k in 0..n {
                let i = k as i32;
                assert_eq!(c.x[k], i as f32 + 0.5, "x of point {k}, big endian {big_endian}");
                assert_eq!(c.y[k], -(i as f32) - 0.25);
                assert_eq!(c.z[k], (i - 1000) as f32);
                assert_eq!(c.intensity[k], (k % 251) as f32);
                assert_eq!(c.ring.as_ref().unwrap()[k], (k % 64) as u16);
                // i16 stamps are nanoseconds, relative to the earliest (-300).
                assert_eq!(c.time.as_ref().unwrap()[k], ((k % 20_000) as f64 * 1e-9) as f32);
                assert_eq!(c.elongation.as_ref().unwrap()[k], i as f32 / 8.0);
                let label = |name: &str| &d.labels.iter().find(|(l, _)| l == name).unwrap().1;
                assert_eq!(label("a")[k], k as u32 * 70_001);
                assert_eq!(label("b")[k], ((k % 200) as i32 - 100).max(0) as u32);
                assert_eq!(label("c")[k], (f64::from(i) * 1.5) as u32);
            }
        }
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
