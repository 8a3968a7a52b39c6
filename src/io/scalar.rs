//! The eight numeric field types of packed point clouds, and the two
//! ecosystems' different numberings of them.

/// A numeric field type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Scalar {
    /// 8-bit signed.
    I8,
    /// 8-bit unsigned.
    U8,
    /// 16-bit signed.
    I16,
    /// 16-bit unsigned.
    U16,
    /// 32-bit signed.
    I32,
    /// 32-bit unsigned.
    U32,
    /// 32-bit float.
    F32,
    /// 64-bit float.
    F64,
}

impl Scalar {
    /// Size in bytes.
    pub fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }

    /// From `sensor_msgs/PointField.datatype` (INT8 = 1, UINT8 = 2, ... FLOAT64 = 8).
    pub fn from_ros(datatype: u8) -> Option<Self> {
        Some(match datatype {
            1 => Scalar::I8,
            2 => Scalar::U8,
            3 => Scalar::I16,
            4 => Scalar::U16,
            5 => Scalar::I32,
            6 => Scalar::U32,
            7 => Scalar::F32,
            8 => Scalar::F64,
            _ => return None,
        })
    }

    /// To `sensor_msgs/PointField.datatype`.
    pub fn to_ros(self) -> u8 {
        match self {
            Scalar::I8 => 1,
            Scalar::U8 => 2,
            Scalar::I16 => 3,
            Scalar::U16 => 4,
            Scalar::I32 => 5,
            Scalar::U32 => 6,
            Scalar::F32 => 7,
            Scalar::F64 => 8,
        }
    }

    /// From `foxglove.PackedElementField.NumericType` (UINT8 = 1, INT8 = 2, ... FLOAT64 = 8).
    pub fn from_foxglove(numeric_type: i32) -> Option<Self> {
        Some(match numeric_type {
            1 => Scalar::U8,
            2 => Scalar::I8,
            3 => Scalar::U16,
            4 => Scalar::I16,
            5 => Scalar::U32,
            6 => Scalar::I32,
            7 => Scalar::F32,
            8 => Scalar::F64,
            _ => return None,
        })
    }

    /// To `foxglove.PackedElementField.NumericType`.
    pub fn to_foxglove(self) -> i32 {
        match self {
            Scalar::U8 => 1,
            Scalar::I8 => 2,
            Scalar::U16 => 3,
            Scalar::I16 => 4,
            Scalar::U32 => 5,
            Scalar::I32 => 6,
            Scalar::F32 => 7,
            Scalar::F64 => 8,
        }
    }

    /// Whether this is an integer type.
    pub fn is_integer(self) -> bool {
        !matches!(self, Scalar::F32 | Scalar::F64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ros_and_foxglove_number_integer_types_differently() {
        assert_eq!(Scalar::from_ros(1), Some(Scalar::I8));
        assert_eq!(Scalar::from_foxglove(1), Some(Scalar::U8));
        assert_eq!(Scalar::from_ros(4), Some(Scalar::U16));
        assert_eq!(Scalar::from_foxglove(4), Some(Scalar::I16));
        for t in 1..=8u8 {
            let s = Scalar::from_ros(t).unwrap();
            assert_eq!(s.to_ros(), t);
            assert_eq!(Scalar::from_foxglove(s.to_foxglove()), Some(s));
        }
        assert_eq!(Scalar::from_ros(0), None);
        assert_eq!(Scalar::from_foxglove(9), None);
    }
}
