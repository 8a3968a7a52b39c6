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
pub mod scalar;
pub mod wire;
#[cfg(feature = "zenoh")]
pub mod zenoh_session;
