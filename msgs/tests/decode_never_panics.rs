//! Random and truncated payloads never panic the decoder and always give a typed error.
use phantom_msgs::types::{
    builtin_interfaces::*, diagnostic_msgs::*, geometry_msgs::*, lifecycle_msgs::*,
    livox_ros_driver2::*, nav_msgs::*, rosgraph_msgs::*, sensor_msgs::*, std_msgs::*,
};
use phantom_msgs::{any, for_each_message_type, samples, CdrError, RosMessage};
use proptest::prelude::*;

/// Decodes `payload` as every supported type; returns how many decoded.
fn decode_all(payload: &[u8]) -> usize {
    let mut ok = 0;
    macro_rules! try_type {
        ($t:ty) => {
            if <$t>::from_cdr(payload).is_ok() {
                ok += 1;
            }
        };
    }
    for_each_message_type!(try_type);
    ok
}

#[test]
fn every_truncation_of_every_sample_is_a_typed_error() {
    let samples = samples::all().expect("samples");
    let mut checked = 0;
    for s in &samples {
        // A fixed-size message tolerates losing up to 3 trailing pad bytes only when it had
        // them; everything shorter than the message itself must fail.
        for cut in 0..s.cdr.len() {
            let r = any::decode_to_json(s.type_name, &s.cdr[..cut]);
            assert!(
                r.is_err(),
                "{} truncated to {cut} of {} bytes decoded: {r:?}",
                s.type_name,
                s.cdr.len()
            );
            checked += 1;
        }
        assert!(any::decode_to_json(s.type_name, &s.cdr)
            .expect("whole sample decodes")
            .is_some());
    }
    assert!(checked > 5_000, "only {checked} truncations checked");
}

#[test]
fn header_errors_name_the_problem() {
    assert_eq!(Bool::from_cdr(&[0, 1]), Err(CdrError::TooShort { len: 2 }));
    assert_eq!(
        Bool::from_cdr(&[0, 7, 0, 0, 1]),
        Err(CdrError::Encapsulation(0, 7))
    );
    assert!(matches!(
        Bool::from_cdr(&[0, 1, 0, 0, 2]),
        Err(CdrError::Malformed { .. })
    ));
    assert!(matches!(
        Bool::from_cdr(&[0, 1, 0, 0, 1, 0, 0, 0, 0]),
        Err(CdrError::TrailingBytes { extra: 4, .. })
    ));
    let big_endian = [0u8, 0, 0, 0, 0, 0, 0, 5, 0, 0, 0, 9];
    assert_eq!(Time::from_cdr(&big_endian), Ok(Time { sec: 5, nanosec: 9 }));
}

#[test]
fn a_huge_sequence_length_is_an_error_not_an_allocation() {
    // Header, then a PointField[] claiming 4 billion elements.
    let mut p = vec![0u8, 1, 0, 0];
    p.extend_from_slice(&[0, 0, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0]); // stamp, frame "" len 1
    p.extend_from_slice(&[1, 0, 0, 0, 1, 0, 0, 0]); // height, width
    p.extend_from_slice(&u32::MAX.to_le_bytes());
    assert!(PointCloud2::from_cdr(&p).is_err());
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 3000, ..ProptestConfig::default() })]

    #[test]
    fn random_bytes_never_panic(body in proptest::collection::vec(any::<u8>(), 0..600), le in any::<bool>()) {
        let mut payload = vec![0u8, u8::from(le), 0, 0];
        payload.extend_from_slice(&body);
        decode_all(&payload);
        decode_all(&body);
    }

    #[test]
    fn mutated_samples_never_panic(index in 0usize..1000, flips in proptest::collection::vec((any::<u16>(), any::<u8>()), 1..8)) {
        let samples = samples::all().expect("samples");
        let s = &samples[index % samples.len()];
        let mut payload = s.cdr.clone();
        for (at, x) in flips {
            let at = usize::from(at) % payload.len();
            payload[at] ^= x;
        }
        let _ = any::decode_to_json(s.type_name, &payload);
        decode_all(&payload);
    }
}
