//! Damaged bags: truncation at many offsets, flipped bytes inside a chunk, a recorder killed
//! with SIGKILL. Reading must never panic, must stop at the damage with an error that names
//! the offset, and tolerant reading must recover every complete chunk before it.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::type_complexity)]
mod common;

use std::path::Path;

use phantom_bag::{BagError, BagReader, BagSummary, Filter, ReadMode, WriterSettings};
use phantom_msgs::Imu;

/// A deterministic xorshift, so failures reproduce.
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
}

fn sample_bag(dir: &Path) -> (std::path::PathBuf, Vec<(String, u64, Vec<u8>)>) {
    let bag = dir.join("full.mcap");
    let settings = WriterSettings {
        chunk_size_bytes: 2048,
        ..WriterSettings::default()
    };
    common::write_samples(&bag, settings);
    let all = BagReader::open(&bag)
        .unwrap()
        .messages(Filter::all())
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            (m.topic().to_owned(), m.log_time, m.data().to_vec())
        })
        .collect();
    (bag, all)
}

fn read_all(
    path: &Path,
    mode: ReadMode,
) -> (
    Vec<(String, u64, Vec<u8>)>,
    Option<BagError>,
    phantom_bag::ReadReport,
) {
    let reader = match BagReader::open(path) {
        Ok(r) => r,
        Err(e) => return (Vec::new(), Some(e), Default::default()),
    };
    let mut it = reader.messages_with(Filter::all(), mode).unwrap();
    let mut got = Vec::new();
    let mut err = None;
    for m in it.by_ref() {
        match m {
            Ok(m) => got.push((m.topic().to_owned(), m.log_time, m.data().to_vec())),
            Err(e) => {
                err = Some(e);
                break;
            }
        }
    }
    (got, err, it.report().clone())
}

#[test]
fn truncation_at_random_offsets_reads_a_prefix_and_names_the_offset() {
    let dir = tempfile::tempdir().unwrap();
    let (bag, all) = sample_bag(dir.path());
    let bytes = std::fs::read(&bag).unwrap();
    let cut_path = dir.path().join("cut.mcap");
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15);
    let mut offsets: Vec<usize> = (0..150)
        .map(|_| (rng.next() % bytes.len() as u64) as usize)
        .collect();
    offsets.extend([0, 1, 8, 9, 20, bytes.len() - 1]);
    let mut recovered_some = 0;
    for cut in offsets {
        std::fs::write(&cut_path, &bytes[..cut]).unwrap();
        // Strict: a prefix of the messages, then an error naming an offset inside the file.
        let (got, err, _) = read_all(&cut_path, ReadMode::Strict);
        assert!(got.len() <= all.len());
        assert_eq!(
            &all[..got.len()],
            &got[..],
            "cut at {cut}: strict read is a prefix"
        );
        let Some(err) = err else {
            // Cut inside the summary section: the data section (ending in its data-end
            // record) is whole, so every message is there and nothing is wrong to report.
            assert_eq!(
                got, all,
                "cut at {cut}: no error, so nothing may be missing"
            );
            continue;
        };
        if cut >= 8 {
            let off = err
                .offset()
                .unwrap_or_else(|| panic!("cut at {cut}: {err} names no offset"));
            assert!(
                off <= cut as u64,
                "cut at {cut}: offset {off} beyond the end"
            );
            assert!(err.to_string().contains(&off.to_string()), "{err}");
        } else {
            assert!(
                matches!(err, BagError::NotMcap { .. }),
                "cut at {cut}: {err}"
            );
            continue;
        }
        // Tolerant: the same prefix, no error, and a report saying where it stopped.
        let (tol, terr, report) = read_all(&cut_path, ReadMode::Tolerant);
        assert!(
            terr.is_none(),
            "cut at {cut}: tolerant read failed: {terr:?}"
        );
        assert_eq!(tol, got, "cut at {cut}");
        assert!(report.stopped.is_some(), "cut at {cut}: {report:?}");
        assert!(report.good_bytes <= cut as u64);
        if !tol.is_empty() {
            recovered_some += 1;
        }
        // info says what was recovered.
        let reader = BagReader::open(&cut_path).unwrap();
        let s = BagSummary::of(&reader, false).unwrap();
        assert_eq!(s.message_count, tol.len() as u64, "cut at {cut}");
        let scan = s
            .scan
            .as_ref()
            .expect("a cut bag has no summary, so info scans");
        assert!(scan.stopped.is_some());
        assert!(s.to_string().contains("stopped at byte"), "{s}");
    }
    assert!(
        recovered_some > 50,
        "most cuts keep some messages ({recovered_some})"
    );
}

#[test]
fn flipped_bytes_inside_a_chunk_are_caught_by_its_crc() {
    let dir = tempfile::tempdir().unwrap();
    let (bag, all) = sample_bag(dir.path());
    let reader = BagReader::open(&bag).unwrap();
    let chunks = reader.mcap_summary().unwrap().chunk_indexes.clone();
    assert!(chunks.len() > 4, "{} chunks", chunks.len());
    let victim = &chunks[chunks.len() / 2];
    let mut bytes = std::fs::read(&bag).unwrap();
    // Inside the compressed data, away from the chunk header.
    let at = (victim.compressed_data_offset().unwrap() + victim.compressed_size / 2) as usize;
    bytes[at] ^= 0x5a;
    bytes[at + 1] ^= 0xff;
    let bad = dir.path().join("flipped.mcap");
    std::fs::write(&bad, &bytes).unwrap();

    for scan in [false, true] {
        let reader = BagReader::open(&bad).unwrap();
        let mode = ReadMode::Strict;
        let mut it = if scan {
            reader.scan(Filter::all(), mode).unwrap()
        } else {
            reader.messages_with(Filter::all(), mode).unwrap()
        };
        let mut got = Vec::new();
        let mut err = None;
        for m in it.by_ref() {
            match m {
                Ok(m) => got.push((m.topic().to_owned(), m.log_time, m.data().to_vec())),
                Err(e) => {
                    err = Some(e);
                    break;
                }
            }
        }
        let err = err.expect("damage is reported");
        assert_eq!(err.offset(), Some(victim.chunk_start_offset), "{err}");
        assert!(err
            .to_string()
            .contains(&victim.chunk_start_offset.to_string()));
        // Everything before the damaged chunk came out intact.
        let before = all
            .iter()
            .filter(|m| m.1 < victim.message_start_time)
            .count();
        assert!(got.len() >= before, "scan={scan}: {} < {before}", got.len());
        assert!(got.iter().all(|m| all.contains(m)));
    }
    // Tolerant reading skips that chunk and reads the rest; info --verify says so.
    let reader = BagReader::open(&bad).unwrap();
    let (tol, terr, report) = read_all(&bad, ReadMode::Tolerant);
    assert!(terr.is_none());
    assert_eq!(report.skipped_chunks.len(), 1, "{report:?}");
    assert_eq!(report.skipped_chunks[0].offset, victim.chunk_start_offset);
    assert!(tol.len() < all.len() && tol.iter().all(|m| all.contains(m)));
    let s = BagSummary::of(&reader, true).unwrap();
    assert!(
        s.to_string().contains(&format!(
            "skipped damaged chunk at byte {}",
            victim.chunk_start_offset
        )),
        "{s}"
    );
}

#[test]
fn arbitrary_garbage_never_panics() {
    let dir = tempfile::tempdir().unwrap();
    let (bag, _) = sample_bag(dir.path());
    let bytes = std::fs::read(&bag).unwrap();
    let path = dir.path().join("garbage.mcap");
    let mut rng = Rng(12345);
    for _ in 0..60 {
        let mut b = bytes.clone();
        for _ in 0..(1 + rng.next() % 8) {
            let i = (rng.next() % b.len() as u64) as usize;
            b[i] = rng.next() as u8;
        }
        std::fs::write(&path, &b).unwrap();
        for mode in [ReadMode::Strict, ReadMode::Tolerant] {
            let _ = read_all(&path, mode);
        }
        if let Ok(r) = BagReader::open(&path) {
            let _ = BagSummary::of(&r, true);
            let _ = BagSummary::of(&r, false);
        }
    }
}

#[test]
fn sigkilled_recorder_leaves_every_complete_chunk_readable() {
    let dir = tempfile::tempdir().unwrap();
    let bag = dir.path().join("killed.mcap");
    let mut child = std::process::Command::new(env!("CARGO_BIN_EXE_phantom-bag-soak"))
        .arg(&bag)
        .spawn()
        .unwrap();
    // Let it write a few hundred KB (many chunks), then kill -9.
    let start = std::time::Instant::now();
    while std::fs::metadata(&bag).map(|m| m.len()).unwrap_or(0) < 400_000 {
        assert!(start.elapsed().as_secs() < 60, "recorder wrote too little");
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
    child.kill().unwrap(); // SIGKILL on Unix
    child.wait().unwrap();

    let reader = BagReader::open(&bag).unwrap();
    assert!(
        reader.mcap_summary().is_none(),
        "a killed writer leaves no summary"
    );
    // Strict reading says the bag was not finished, naming where it ends.
    let (strict, err, _) = read_all(&bag, ReadMode::Strict);
    let err = err.expect("unfinished bag is reported in strict mode");
    assert!(err.offset().is_some(), "{err}");
    let mut it = reader
        .messages_tolerant(Filter::topics(["/bno055/imu"]))
        .unwrap();
    let imu: Vec<Imu> = it
        .by_ref()
        .map(|m| m.unwrap().decode::<Imu>().unwrap())
        .collect();
    let report = it.report().clone();
    assert!(imu.len() > 100, "recovered {} IMU messages", imu.len());
    // Nothing lost inside the recovered part: the recorder's counter runs without gaps.
    for (i, m) in imu.iter().enumerate() {
        assert_eq!(m.linear_acceleration.x, i as f64);
    }
    // Every complete chunk was read: what follows the last good byte is less than one
    // chunk-sized record (the one being written when the process died).
    assert!(report.skipped_chunks.is_empty(), "{report:?}");
    assert!(
        report.file_bytes - report.good_bytes < 200_000,
        "{report:?}"
    );
    assert!(strict.len() >= imu.len());
    let s = BagSummary::of(&reader, false).unwrap();
    assert!(s.message_count >= imu.len() as u64);
    assert!(s.to_string().contains("Recovery:"), "{s}");
}
