//! Converters: public data sets into lidarflow's drive-log layout
//! ([`crate::io::drive_log`]), so every pipeline and `lidarflow eval` run on them unchanged.
//!
//! Each converter reads its data set's own files and writes one drive log; the
//! stream codecs in [`crate::io`] and the operators in [`crate::ops`] never call
//! into a converter.

pub mod kitti;
pub mod waymo;

use std::path::{Path, PathBuf};

/// What a conversion did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ConvertReport {
    /// Frames written.
    pub frames: usize,
    /// Frames with truth boxes.
    pub with_boxes: usize,
    /// Frames with per-point labels.
    pub with_labels: usize,
    /// Warnings (missing files).
    pub warnings: Vec<String>,
}

/// The log of part `name` (a sequence, a segment) of a conversion into `out`:
/// `out` itself when it is the only part, `OUT-NAME.mcap` beside it otherwise.
pub fn part_log(out: &Path, name: &str, several: bool) -> PathBuf {
    if several {
        let stem = out.file_stem().unwrap_or_default().to_string_lossy();
        out.with_file_name(format!("{stem}-{name}.mcap"))
    } else {
        out.to_path_buf()
    }
}
