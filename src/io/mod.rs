//! Reading and writing the ecosystem's formats: MCAP logs and the point-cloud
//! and box messages inside them (ROS 2 CDR, ROS 1, Foxglove protobuf/JSON).

pub mod cloud;
pub mod drive_log;
pub mod foxglove;
pub mod inspect;
pub mod kitti;
mod mcap_feed;
pub mod mcap_out;
pub mod mcap_sink;
pub mod mcap_source;
pub mod packed;
#[cfg(feature = "rerun")]
pub mod rerun_sink;
pub mod ros;
pub mod scalar;
pub mod wire;
#[cfg(feature = "zenoh")]
pub mod zenoh_io;

use crate::pipeline::OpSpec;

/// The operators this module registers.
pub(crate) const OPS: [OpSpec; 3] = [mcap_source::SPEC, mcap_sink::SPEC, drive_log::SPEC];
