//! Converters: public data sets into lidarflow's drive-log layout
//! ([`crate::io::drive_log`]), so every pipeline and `lidarflow eval` run on them unchanged.
//!
//! Each converter reads its data set's own files and writes one drive log; the
//! stream codecs in [`crate::io`] and the operators in [`crate::ops`] never call
//! into a converter.

pub mod kitti;
pub mod waymo;
