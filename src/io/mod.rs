//! The ecosystem's formats: MCAP logs and the point-cloud, box and label
//! messages inside them (ROS 2 CDR, ROS 1, Foxglove protobuf/JSON), read and
//! written as plain data. Nothing here knows about pipelines; the operators in
//! [`crate::ops`] wrap these readers and writers.

pub mod cloud;
pub mod drive_log;
pub mod foxglove;
pub mod inspect;
pub mod labelled;
mod mcap_feed;
pub mod mcap_out;
pub mod mcap_reader;
pub mod output_log;
pub mod packed;
pub mod ros;
pub mod rosbag2;
pub mod scalar;
pub mod tf;
pub mod wire;
#[cfg(feature = "zenoh")]
pub mod zenoh_session;

use std::path::{Path, PathBuf};

/// The files in `dir` whose extension is `extension`, sorted by name.
pub fn files_with_extension(dir: &Path, extension: &str) -> crate::error::Result<Vec<PathBuf>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| crate::error::Error::file(dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == extension))
        .collect();
    files.sort();
    Ok(files)
}
