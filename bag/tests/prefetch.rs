//! Chunks decoded ahead on a worker thread (the default) give exactly what decoding them
//! inline gives: the same messages in the same order, the same error at the same offset, the
//! same report — on a good bag, a bag with a damaged chunk, strict and tolerant, with filters.
#![allow(clippy::unwrap_used, clippy::expect_used)]
mod common;

use phantom_bag::{BagReader, Filter, ReadMode, WriterSettings};

/// Everything a read shows: messages (topic, log time, bytes), the error text, the report.
fn read(path: &std::path::Path, prefetch: usize, filter: Filter, mode: ReadMode) -> String {
    let mut reader = BagReader::open(path).unwrap();
    reader.set_prefetch_chunks(prefetch);
    let mut it = reader.messages_with(filter, mode).unwrap();
    let mut out = String::new();
    for m in it.by_ref() {
        match m {
            Ok(m) => out += &format!("{} {} {:?}\n", m.topic(), m.log_time, m.data()),
            Err(e) => out += &format!("error: {e}\n"),
        }
    }
    out + &format!("{:?}", it.report())
}

#[test]
fn prefetched_reads_equal_inline_reads_on_good_and_damaged_bags() {
    let dir = tempfile::tempdir().unwrap();
    let good = dir.path().join("good.mcap");
    let settings = WriterSettings {
        chunk_size_bytes: 1024,
        ..WriterSettings::default()
    };
    common::write_samples(&good, settings);
    let chunks = BagReader::open(&good)
        .unwrap()
        .mcap_summary()
        .unwrap()
        .chunk_indexes
        .clone();
    assert!(chunks.len() > 6, "{} chunks", chunks.len());
    // Damage two chunks' compressed data (the summary stays intact, so reads are indexed).
    let mut bytes = std::fs::read(&good).unwrap();
    for victim in [&chunks[2], &chunks[chunks.len() - 2]] {
        let at = (victim.compressed_data_offset().unwrap() + victim.compressed_size / 2) as usize;
        bytes[at] ^= 0xa5;
    }
    let bad = dir.path().join("bad.mcap");
    std::fs::write(&bad, &bytes).unwrap();

    let start = chunks[1].message_start_time;
    let end = chunks[chunks.len() - 3].message_end_time;
    let topic = common::topic_of("sensor_msgs/msg/Imu");
    let filters = [
        Filter::all(),
        Filter::topics([topic.clone()]),
        Filter {
            start_ns: Some(start),
            end_ns: Some(end),
            ..Filter::all()
        },
    ];
    for bag in [&good, &bad] {
        for filter in &filters {
            for mode in [ReadMode::Strict, ReadMode::Tolerant] {
                let inline = read(bag, 0, filter.clone(), mode);
                assert!(inline.lines().count() >= 2, "no message: {inline}");
                for depth in [1, 2, 8] {
                    let ahead = read(bag, depth, filter.clone(), mode);
                    assert_eq!(
                        ahead,
                        inline,
                        "{} {filter:?} {mode:?}, prefetch {depth}",
                        bag.display()
                    );
                }
            }
        }
    }
    // The damage is seen through the prefetcher too.
    let strict = read(&bad, 2, Filter::all(), ReadMode::Strict);
    assert!(
        strict.contains("error: ") && strict.contains(&chunks[2].chunk_start_offset.to_string()),
        "{strict}"
    );
}

#[test]
fn dropping_a_read_midway_stops_the_worker() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("b.mcap");
    let settings = WriterSettings {
        chunk_size_bytes: 512,
        ..WriterSettings::default()
    };
    common::write_samples(&bag, settings);
    // Take a few messages and drop the iterator with the worker's queue full; repeat so a
    // leaked or stuck worker would show up as a hang.
    for _ in 0..50 {
        let reader = BagReader::open(&bag).unwrap();
        let mut it = reader.messages(Filter::all()).unwrap();
        assert!(it.next().unwrap().is_ok());
        drop(it);
    }
}
