//! The part of `waymo.open_dataset.Frame` the converter reads, written from
//! the upstream `dataset.proto` and `label.proto` (v1.4) with their field
//! numbers, as prost structs. Repeated doubles are proto2's unpacked ones, as
//! upstream writes them; prost reads packed ones too.

/// `waymo.open_dataset.Frame`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Frame {
    /// The segment's context: name and sensor calibrations.
    #[prost(message, optional, tag = "1")]
    pub context: Option<Context>,
    /// Frame start time, µs since the epoch.
    #[prost(int64, optional, tag = "2")]
    pub timestamp_micros: Option<i64>,
    /// The vehicle's pose in the world (4×4, row-major).
    #[prost(message, optional, tag = "3")]
    pub pose: Option<Transform>,
    /// One per LiDAR.
    #[prost(message, repeated, tag = "5")]
    pub lasers: Vec<Laser>,
    /// 3D boxes in the vehicle frame.
    #[prost(message, repeated, tag = "6")]
    pub laser_labels: Vec<Label>,
}

/// `Context`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Context {
    /// The segment's name.
    #[prost(string, optional, tag = "1")]
    pub name: Option<String>,
    /// One per LiDAR.
    #[prost(message, repeated, tag = "3")]
    pub laser_calibrations: Vec<LaserCalibration>,
}

/// `LaserCalibration`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct LaserCalibration {
    /// `LaserName.Name`: 1 TOP, 2 FRONT, 3 SIDE_LEFT, 4 SIDE_RIGHT, 5 REAR.
    #[prost(int32, optional, tag = "1")]
    pub name: Option<i32>,
    /// Inclination of each beam, radians, bottom row first; empty for the
    /// uniformly spaced LiDARs, which give only the bounds.
    #[prost(double, repeated, packed = "false", tag = "2")]
    pub beam_inclinations: Vec<f64>,
    /// Smallest inclination, radians.
    #[prost(double, optional, tag = "3")]
    pub beam_inclination_min: Option<f64>,
    /// Largest inclination, radians.
    #[prost(double, optional, tag = "4")]
    pub beam_inclination_max: Option<f64>,
    /// The LiDAR in the vehicle frame.
    #[prost(message, optional, tag = "5")]
    pub extrinsic: Option<Transform>,
}

/// `Transform`: a 4×4 matrix, row-major.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Transform {
    /// 16 values.
    #[prost(double, repeated, packed = "false", tag = "1")]
    pub transform: Vec<f64>,
}

/// `Laser`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct Laser {
    /// `LaserName.Name`.
    #[prost(int32, optional, tag = "1")]
    pub name: Option<i32>,
    /// The strongest return.
    #[prost(message, optional, tag = "2")]
    pub ri_return1: Option<RangeImage>,
    /// The second-strongest return.
    #[prost(message, optional, tag = "3")]
    pub ri_return2: Option<RangeImage>,
}

/// `RangeImage`: each image a zlib-compressed serialised matrix.
#[derive(Clone, PartialEq, prost::Message)]
pub struct RangeImage {
    /// `MatrixFloat` [rows, cols, 4]: range, intensity, elongation, no-label zone.
    #[prost(bytes = "vec", optional, tag = "2")]
    pub range_image_compressed: Option<Vec<u8>>,
    /// `MatrixFloat` [rows, cols, 6]: the vehicle's pose per pixel (roll, pitch,
    /// yaw, x, y, z) in the world; the top LiDAR's only.
    #[prost(bytes = "vec", optional, tag = "4")]
    pub range_image_pose_compressed: Option<Vec<u8>>,
    /// `MatrixInt32` [rows, cols, 2]: instance id, semantic class; labelled frames of the top LiDAR (v1.4+).
    #[prost(bytes = "vec", optional, tag = "6")]
    pub segmentation_label_compressed: Option<Vec<u8>>,
}

/// `MatrixShape`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct MatrixShape {
    /// Dimensions, outermost first.
    #[prost(int32, repeated, packed = "false", tag = "1")]
    pub dims: Vec<i32>,
}

/// `MatrixFloat`: values row-major in `shape`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct MatrixFloat {
    /// The values.
    #[prost(float, repeated, tag = "1")]
    pub data: Vec<f32>,
    /// Their shape.
    #[prost(message, optional, tag = "2")]
    pub shape: Option<MatrixShape>,
}

/// `MatrixInt32`.
#[derive(Clone, PartialEq, prost::Message)]
pub struct MatrixInt32 {
    /// The values.
    #[prost(int32, repeated, tag = "1")]
    pub data: Vec<i32>,
    /// Their shape.
    #[prost(message, optional, tag = "2")]
    pub shape: Option<MatrixShape>,
}

/// `Label` (the LiDAR's 3D boxes).
#[derive(Clone, PartialEq, prost::Message)]
pub struct Label {
    /// The box.
    #[prost(message, optional, tag = "1")]
    pub r#box: Option<LabelBox>,
    /// `Label.Type`: 1 vehicle, 2 pedestrian, 3 sign, 4 cyclist.
    #[prost(int32, optional, tag = "3")]
    pub r#type: Option<i32>,
    /// Object id, unique in the segment.
    #[prost(string, optional, tag = "4")]
    pub id: Option<String>,
    /// LiDAR points in the box.
    #[prost(int32, optional, tag = "7")]
    pub num_lidar_points_in_box: Option<i32>,
}

/// `Label.Box`: centre, size and heading in the vehicle frame.
#[derive(Clone, PartialEq, prost::Message)]
pub struct LabelBox {
    /// Centre x, metres.
    #[prost(double, optional, tag = "1")]
    pub center_x: Option<f64>,
    /// Centre y.
    #[prost(double, optional, tag = "2")]
    pub center_y: Option<f64>,
    /// Centre z.
    #[prost(double, optional, tag = "3")]
    pub center_z: Option<f64>,
    /// Extent across the heading, metres.
    #[prost(double, optional, tag = "4")]
    pub width: Option<f64>,
    /// Extent along the heading.
    #[prost(double, optional, tag = "5")]
    pub length: Option<f64>,
    /// Vertical extent.
    #[prost(double, optional, tag = "6")]
    pub height: Option<f64>,
    /// Rotation about +z from the vehicle's x axis, radians.
    #[prost(double, optional, tag = "7")]
    pub heading: Option<f64>,
}
