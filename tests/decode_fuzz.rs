//! Fuzzing the decoders with arbitrary bytes and arbitrary layouts: they
//! return errors, never panic, and never allocate from an unchecked length.

use lidarflow::io::cloud::CloudFormat;
use lidarflow::io::packed::PackedField;
use lidarflow::io::ros;
use lidarflow::io::scalar::Scalar;
use lidarflow::io::wire::WireWriter;
use proptest::prelude::*;

const FORMATS: [CloudFormat; 4] = [
    CloudFormat::Ros2,
    CloudFormat::Ros1,
    CloudFormat::FoxgloveProtobuf,
    CloudFormat::FoxgloveJson,
];

proptest! {
    #![proptest_config(ProptestConfig { cases: 512, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
        for format in FORMATS {
            let _ = format.decode(&bytes, &["semantic"]);
        }
    }

    #[test]
    fn cdr_prefix_with_huge_lengths_never_panics(tail in proptest::collection::vec(any::<u8>(), 0..64), len in any::<u32>()) {
        // Valid encapsulation and header, then a field count or string length from the fuzzer.
        let mut bytes = vec![0, 1, 0, 0, 1, 0, 0, 0, 2, 0, 0, 0];
        bytes.extend_from_slice(&len.to_le_bytes());
        bytes.extend_from_slice(&tail);
        let _ = CloudFormat::Ros2.decode(&bytes, &[]);
    }

    #[test]
    fn arbitrary_layouts_decode_or_fail_cleanly(
        fields in proptest::collection::vec((0usize..40, 1u8..=8, 0usize..3), 0..6),
        step in 0usize..48, width in 0usize..20, flip in proptest::collection::vec(any::<u8>(), 0..4),
    ) {
        let names = ["x", "y", "z", "intensity", "ring", "t"];
        let fields: Vec<PackedField> = fields
            .iter()
            .enumerate()
            .map(|(i, &(offset, ty, count))| PackedField {
                name: names[i % names.len()].into(),
                offset,
                scalar: Scalar::from_ros(ty).unwrap(),
                count,
            })
            .collect();
        let w = WireWriter::cdr(ros::pointcloud2_capacity(fields.len(), step, width));
        let mut msg = ros::write_pointcloud2(w, 1, "f", &fields, step, width, true, |d| d.iter_mut().for_each(|b| *b = 0x41));
        for (i, b) in flip.iter().enumerate() {
            let at = (*b as usize * 7 + i * 13) % msg.len().max(1);
            if let Some(byte) = msg.get_mut(at) {
                *byte ^= 0xff;
            }
        }
        if let Ok(decoded) = CloudFormat::Ros2.decode(&msg, &["ring"]) {
            prop_assert!(decoded.cloud.points.len() <= decoded.cloud.layout.input_points);
            prop_assert!(decoded.cloud.layout.input_points <= msg.len());
        }
    }
}
