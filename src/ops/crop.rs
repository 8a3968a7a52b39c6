//! `crop`: keep the points inside a box, a range and a field of view, outside
//! the ego vehicle ([`crate::filter::crop`]).

use super::{OpSpec, ParamDefault, ParamKind, ParamSpec, Params};
use crate::error::Result;
use crate::filter::crop::{crop, Aabb, CropConfig};
use crate::frame::Frame;
use crate::runtime::{NodeBody, Operator, Role};

/// The `crop` operator.
#[derive(Debug, Clone, Copy)]
pub struct CropStage(pub CropConfig);

impl Operator for CropStage {
    fn process(&mut self, mut frame: Frame) -> Result<Frame> {
        let removed = crop(&mut frame, &self.0)?;
        tracing::debug!("crop: frame {}: {removed} points removed", frame.seq);
        Ok(frame)
    }
}

pub(super) const SPEC: OpSpec = OpSpec {
    name: "crop",
    role: Role::Operator,
    summary: "Keeps the points inside `box` (bounds inclusive, as PCL CropBox; `negative` keeps the outside), within `range` of the sensor and its `azimuth` / `elevation` limits, and outside the `ego` box. Removed points are still written, with label 0. Put it before geometry.",
    params: &[
        ParamSpec { name: "box", kind: ParamKind::Floats { len: 6 }, default: ParamDefault::Optional, doc: "[x_min, x_max, y_min, y_max, z_min, z_max] metres in the cloud's frame" },
        ParamSpec { name: "negative", kind: ParamKind::Bool, default: ParamDefault::Value("false"), doc: "keep the points outside `box` instead" },
        ParamSpec { name: "range", kind: ParamKind::Floats { len: 2 }, default: ParamDefault::Optional, doc: "[min, max] distance from the sensor, metres" },
        ParamSpec { name: "azimuth", kind: ParamKind::Floats { len: 2 }, default: ParamDefault::Optional, doc: "[from, to] degrees counter-clockwise from +x: [-45, 45] the front, [135, -135] the back" },
        ParamSpec { name: "elevation", kind: ParamKind::Floats { len: 2 }, default: ParamDefault::Optional, doc: "[min, max] degrees above the sensor's xy plane" },
        ParamSpec { name: "ego", kind: ParamKind::Floats { len: 6 }, default: ParamDefault::Optional, doc: "[x_min, x_max, y_min, y_max, z_min, z_max] of the vehicle's own body, removed" },
        ParamSpec { name: "sensor_origin", kind: ParamKind::Floats { len: 3 }, default: ParamDefault::Optional, doc: "the sensor's position in the cloud's frame, range and angles measured from it (unset = the frame's, from its source)" },
    ],
    replicable: true,
    build: |p, _| {
        let config = config_of(p);
        Ok(NodeBody::Operator(Box::new(move || Ok(Box::new(CropStage(config)) as Box<dyn Operator>))))
    },
};

fn config_of(p: &Params) -> CropConfig {
    let floats = |name: &str| p.optional_floats(name).map(|v| v.iter().map(|&x| x as f32).collect::<Vec<f32>>());
    let pair = |name: &str| floats(name).map(|v| [v[0], v[1]]);
    let bounds = |name: &str| floats(name).map(|v| Aabb::from_bounds([v[0], v[1], v[2], v[3], v[4], v[5]]));
    CropConfig {
        inside: bounds("box"),
        negative: p.bool("negative"),
        range: pair("range"),
        azimuth: pair("azimuth"),
        elevation: pair("elevation"),
        ego: bounds("ego"),
        sensor: floats("sensor_origin").map(|o| [o[0], o[1], o[2]]),
    }
}
