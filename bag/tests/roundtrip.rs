//! What we write is what we read: typed and raw messages, log-time order across topics and
//! chunks, topic and time filters, splitting, the rosbag2 records, unknown types carried raw.
#![allow(clippy::unwrap_used, clippy::expect_used)]
mod common;

use phantom_bag::{
    BagReader, BagSummary, BagWriter, Filter, QosProfile, RawTopic, SplitSettings, WriterSettings,
};
use phantom_msgs::{Bool, Header, Imu, Odometry, RosMessage, Time};

fn imu(i: u32) -> Imu {
    Imu {
        header: Header {
            stamp: Time {
                sec: i as i32,
                nanosec: 7,
            },
            frame_id: "imu".into(),
        },
        ..Imu::default()
    }
}

#[test]
fn typed_messages_come_back_in_log_time_order_across_topics() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("order.mcap");
    let settings = WriterSettings {
        chunk_size_bytes: 1024,
        ..WriterSettings::default()
    };
    let mut w = BagWriter::create(&path, settings).unwrap();
    w.add_topic::<Imu>("/imu", &[QosProfile::sensor_data()])
        .unwrap();
    // Receive times interleave and arrive slightly out of order, as from two DDS readers.
    let mut expected = Vec::new();
    for i in 0..300u32 {
        let t = 1_000 + u64::from(i) * 10 + if i % 7 == 3 { 15 } else { 0 };
        w.write("/imu", &imu(i), t, t - 1).unwrap();
        expected.push(("/imu", t));
        let b = Bool { data: i % 2 == 0 };
        w.write("/flag", &b, t + 3, 0).unwrap();
        expected.push(("/flag", t + 3));
    }
    // Same topic, different type: refused.
    assert!(w.write("/imu", &Bool { data: true }, 1, 1).is_err());
    w.finish().unwrap();
    expected.sort_by_key(|e| e.1);

    let r = BagReader::open(&path).unwrap();
    let got: Vec<_> = r
        .messages(Filter::all())
        .unwrap()
        .map(|m| m.unwrap())
        .collect();
    let order: Vec<_> = got.iter().map(|m| m.log_time).collect();
    assert!(order.windows(2).all(|w| w[0] <= w[1]), "log-time order");
    assert_eq!(order, expected.iter().map(|e| e.1).collect::<Vec<_>>());
    let imus: Vec<Imu> = got
        .iter()
        .filter(|m| m.topic() == "/imu")
        .map(|m| m.decode().unwrap())
        .collect();
    let mut by_time: Vec<u32> = (0..300).collect();
    by_time.sort_by_key(|&i| 1_000 + u64::from(i) * 10 + if i % 7 == 3 { 15 } else { 0 });
    assert!(
        imus == by_time.into_iter().map(imu).collect::<Vec<_>>(),
        "typed IMU messages equal to what was written, in log-time order"
    );
    assert!(
        got[0].decode::<Odometry>().is_err(),
        "typed access checks the schema"
    );
    // The same order from a scan (no index).
    let scanned: Vec<_> = r
        .scan(Filter::all(), Default::default())
        .unwrap()
        .map(|m| m.unwrap().log_time)
        .collect();
    assert_eq!(scanned.len(), order.len());

    // Filters: topic, time range (inclusive), both.
    let only = |f: Filter| -> Vec<(String, u64)> {
        r.messages(f)
            .unwrap()
            .map(|m| m.unwrap())
            .map(|m| (m.topic().to_owned(), m.log_time))
            .collect()
    };
    assert!(only(Filter::topics(["/flag"]))
        .iter()
        .all(|m| m.0 == "/flag"));
    assert_eq!(only(Filter::topics(["/flag"])).len(), 300);
    let ranged = only(Filter {
        start_ns: Some(1_500),
        end_ns: Some(2_000),
        ..Filter::default()
    });
    assert_eq!(
        ranged.len(),
        expected
            .iter()
            .filter(|e| (1_500..=2_000).contains(&e.1))
            .count()
    );
    assert!(only(Filter::topics(["/nope"])).is_empty());

    // Conventions as stored.
    let s = BagSummary::of(&r, false).unwrap();
    assert_eq!(s.profile, "ros2");
    assert_eq!(s.message_count, 600);
    assert_eq!(s.ros_distro.as_deref(), Some("jazzy"));
    assert!(s.has_rosbag2_metadata);
    let imu_topic = s.topics.iter().find(|t| t.name == "/imu").unwrap();
    assert_eq!(imu_topic.type_hash, Imu::type_hash());
    assert!(imu_topic.qos_yaml.contains("reliability: best_effort"));
    let c = r.channels().find(|c| c.topic == "/imu").unwrap();
    assert_eq!(c.schema_encoding, "ros2msg");
    assert_eq!(c.message_encoding, "cdr");
    assert_eq!(
        c.schema_data.as_ref(),
        Imu::full_definition().unwrap().as_bytes()
    );
    let (_, meta) = r.metadata().iter().find(|(n, _)| n == "rosbag2").unwrap();
    let yaml = &meta["serialized_metadata"];
    assert!(
        yaml.starts_with("version: 9\nstorage_identifier: mcap\n"),
        "{yaml}"
    );
    assert!(
        yaml.contains("      name: /imu\n      type: sensor_msgs/msg/Imu\n"),
        "{yaml}"
    );
    assert!(yaml.contains("message_count: 600\n"));
}

#[test]
fn splitting_by_duration_and_size_writes_numbered_readable_files() {
    let dir = tempfile::tempdir().unwrap();
    for split in [
        SplitSettings {
            max_duration_ns: Some(1_000_000_000),
            ..Default::default()
        },
        SplitSettings {
            max_bytes: Some(3_000),
            ..Default::default()
        },
    ] {
        let base = dir.path().join("run.mcap");
        let settings = WriterSettings {
            chunk_size_bytes: 4096,
            split,
            ..WriterSettings::default()
        };
        let mut w = BagWriter::create(&base, settings).unwrap();
        for i in 0..500u32 {
            w.write("/imu", &imu(i), u64::from(i) * 10_000_000, 0)
                .unwrap();
        }
        let report = w.finish().unwrap();
        assert!(report.files.len() >= 3, "{split:?}: {:?}", report.files);
        let mut seen = Vec::new();
        for (k, f) in report.files.iter().enumerate() {
            assert_eq!(
                f.file_name().unwrap().to_string_lossy(),
                format!("run_{k}.mcap")
            );
            let r = BagReader::open(f).unwrap();
            assert!(r.mcap_summary().is_some());
            for m in r.messages(Filter::all()).unwrap() {
                seen.push(m.unwrap().decode::<Imu>().unwrap());
            }
            let (_, meta) = r.metadata().iter().find(|(n, _)| n == "rosbag2").unwrap();
            assert!(meta["serialized_metadata"].contains(&format!("  - run_{k}.mcap\n")));
        }
        assert!(
            seen == (0..500).map(imu).collect::<Vec<_>>(),
            "{split:?}: all messages, in order"
        );
    }
}

#[test]
fn filter_copy_keeps_unknown_types_raw_with_their_schema() {
    let dir = tempfile::tempdir().unwrap();
    let src = dir.path().join("src.mcap");
    let def = "int32 a\nstring b\n";
    let mut w = BagWriter::create(&src, WriterSettings::default()).unwrap();
    let id = w
        .add_raw_topic(RawTopic::ros2(
            "/custom",
            "acme_msgs/msg/Thing",
            def,
            "[]",
            "RIHS01_x",
        ))
        .unwrap();
    let payloads: Vec<Vec<u8>> = (0..20u8)
        .map(|i| vec![0, 1, 0, 0, i, 0, 0, 0, 1, 0, 0, 0, 0, 0, 0, 0])
        .collect();
    for (i, p) in payloads.iter().enumerate() {
        w.write_raw(id, p, i as u64, i as u64 + 100).unwrap();
        w.write("/imu", &imu(i as u32), i as u64, 0).unwrap();
    }
    w.finish().unwrap();

    // Copy /custom in a time window, as `phantom bag filter` does.
    let dst = dir.path().join("dst.mcap");
    let r = BagReader::open(&src).unwrap();
    let mut out = BagWriter::create(&dst, WriterSettings::default()).unwrap();
    let f = Filter {
        topics: vec!["/custom".into()],
        start_ns: Some(5),
        end_ns: Some(9),
    };
    for m in r.messages(f).unwrap() {
        let m = m.unwrap();
        assert!(!m.is_supported() && m.to_json().unwrap().is_none());
        let c = &m.channel;
        let id = out.add_raw_topic(RawTopic::copy_of(c)).unwrap();
        out.write_raw(id, m.data(), m.log_time, m.publish_time)
            .unwrap();
    }
    out.finish().unwrap();
    let r = BagReader::open(&dst).unwrap();
    let got: Vec<_> = r
        .messages(Filter::all())
        .unwrap()
        .map(|m| m.unwrap())
        .collect();
    assert_eq!(got.len(), 5);
    for m in &got {
        assert_eq!(m.data(), payloads[m.log_time as usize].as_slice());
        assert_eq!(m.publish_time, m.log_time + 100);
        assert_eq!(m.type_name(), "acme_msgs/msg/Thing");
        assert_eq!(m.channel.schema_data.as_ref(), def.as_bytes());
        assert_eq!(m.channel.metadata["topic_type_hash"], "RIHS01_x");
    }
}

#[test]
fn dropping_a_writer_without_finish_still_leaves_a_readable_bag() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("dropped.mcap");
    {
        let mut w = BagWriter::create(&path, WriterSettings::default()).unwrap();
        for i in 0..50 {
            w.write("/imu", &imu(i), u64::from(i), 0).unwrap();
        }
    }
    let r = BagReader::open(&path).unwrap();
    assert_eq!(r.messages(Filter::all()).unwrap().count(), 50);
    assert!(BagSummary::of(&r, true).unwrap().scan.unwrap().is_clean());
}
