//! The network (paper §III-B, DESIGN §5): weak-label training in burn and
//! inference for the `segment` operator.
//!
//! [`backbone`] puts the two backbones behind one interface of units and
//! per-unit outputs. [`range_image`] lays a cloud out as a rings × azimuth
//! image and takes labels back to every point; [`range_net`] is the `range`
//! backbone, a conv2d U-Net with the paper's reconstruction attention,
//! presence and cluster heads, and a detection head when trained for it;
//! [`sub_cloud`] lays a cloud out as a voxel sub-cloud with its levels and
//! neighbour indices; [`fg_net`] is the `fgnet` backbone, the paper's
//! FG-Net-style point network over it; [`direct_conv`] runs its
//! convolutions for inference without burn (the `segment` operator's default,
//! measured 0.3-0.4× Flex's time); [`detection`] encodes
//! boxes for that head and holds its losses; [`losses`] holds the loss
//! functions; [`dataset`] runs the front end over drive logs into training
//! frames; [`train`] is the trainer with the six
//! losses and the pseudo-label refresh through the merge; [`model`] saves,
//! loads and runs a trained model; [`region_vote`] votes its labels over the
//! front end's clusters after inference.
//!
//! Network class `k` is class id `k + 1` of the class table (`unlabelled` is
//! never predicted).

pub mod backbone;
pub mod dataset;
pub mod detection;
pub mod direct_conv;
pub mod fg_net;
pub mod losses;
pub mod model;
pub mod range_image;
pub mod range_net;
pub mod region_vote;
pub mod shared_clicks;
pub mod sub_cloud;
pub mod tap_conv;
pub mod train;

pub use model::{Prediction, SegmentModel};

use burn::tensor::Device;

/// A model for inference on `backend`: `direct` (its weights read through burn
/// on Flex once, then run by [`direct_conv`]) or a burn CPU backend by name
/// ([`cpu_device`]). `load` gets the device the weights go to.
pub fn inference_model(
    backend: &str,
    load: impl FnOnce(&Device) -> crate::Result<SegmentModel>,
) -> crate::Result<SegmentModel> {
    let direct = backend == "direct";
    let model = load(&cpu_device(if direct { "flex" } else { backend })?)?;
    Ok(if direct { model.with_direct_inference() } else { model })
}

/// A CPU backend by name: `flex` (the default, measured faster: `lidarflow bench segment`) or `ndarray`.
pub fn cpu_device(name: &str) -> crate::Result<Device> {
    match name {
        "flex" => Ok(Device::flex()),
        #[allow(deprecated)] // NdArray stays measurable until upstream removes it.
        "ndarray" => Ok(Device::ndarray()),
        other => Err(crate::Error::msg(format!(
            "unknown backend '{other}' (flex or ndarray{})",
            if cfg!(any(feature = "wgpu", feature = "cuda")) {
                "; GPU backends: wgpu, cuda"
            } else {
                ""
            }
        ))),
    }
}
