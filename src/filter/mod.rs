//! The filters every LiDAR pipeline starts with, on a frame's working cloud
//! before any stage annotates it: [`crop`] (box, range, field of view, the ego
//! vehicle), [`voxel`] (voxel-grid downsampling) and [`outlier`] (statistical
//! or radius outlier removal). PCL's PassThrough / CropBox, VoxelGrid and
//! StatisticalOutlierRemoval / RadiusOutlierRemoval are the reference
//! behaviour; each module says where it follows them and where it differs.
//!
//! Every input point is still written by the sinks: a removed point keeps its
//! own values with label 0, and a point merged into a voxel takes its voxel's
//! labels ([`Frame::retain_points`], [`Frame::merge_points`]).

pub mod crop;
pub mod outlier;
pub mod voxel;

use crate::error::{Error, Result};
use crate::frame::Frame;

/// Refuse a frame a stage has annotated: its graph and labels index the points.
fn check_unannotated(frame: &Frame, filter: &str) -> Result<()> {
    if frame.is_annotated() {
        return Err(Error::msg(format!(
            "{filter} must come before the stages that annotate points (geometry, expand, ...): this frame is annotated already"
        )));
    }
    Ok(())
}
