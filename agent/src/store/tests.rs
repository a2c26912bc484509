//! Store tests: durability across reopen, corruption detected by checksum (torn write,
//! flipped byte in payload or header, truncation, garbage), quarantine, leftovers of
//! interrupted writes, and a writer process killed with SIGKILL.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use super::*;
use std::time::{Duration, Instant};

fn key(robot: u32, index: u32) -> EntryKey {
    EntryKey { robot, index }
}

fn payload(n: u32) -> Vec<u8> {
    (0..1000 + n).map(|i| (i * 31 + n) as u8).collect()
}

#[test]
fn entries_survive_reopen_and_puts_are_idempotent() {
    let dir = tempfile::tempdir().unwrap();
    let (mut s, report) = SubmapStore::open(dir.path()).unwrap();
    assert_eq!(report, OpenReport::default());
    for i in 0..5 {
        assert_eq!(s.put(key(1, i), &payload(i)).unwrap(), PutOutcome::Stored);
    }
    assert_eq!(
        s.put(key(1, 2), &payload(2)).unwrap(),
        PutOutcome::AlreadyPresent
    );
    let err = s.put(key(1, 2), &payload(9)).unwrap_err().to_string();
    assert!(err.contains("immutable"), "{err}");
    drop(s);
    let (mut s, report) = SubmapStore::open(dir.path()).unwrap();
    assert_eq!(report.entries, 5);
    assert!(report.quarantined.is_empty());
    for i in 0..5 {
        assert_eq!(s.get(key(1, i)).unwrap(), Some(payload(i)));
        assert_eq!(s.index()[&key(1, i)], content_hash(&payload(i)));
    }
    assert_eq!(s.get(key(3, 0)).unwrap(), None);
}

fn object_of(s: &SubmapStore, k: EntryKey) -> PathBuf {
    s.root()
        .join("objects")
        .join(format!("{}.smap", hex(&s.index()[&k])))
}

#[test]
fn a_flipped_byte_or_a_truncation_is_quarantined_and_listed_missing() {
    let dir = tempfile::tempdir().unwrap();
    let (mut s, _) = SubmapStore::open(dir.path()).unwrap();
    for i in 0..3 {
        s.put(key(0, i), &payload(i)).unwrap();
    }
    let flipped = object_of(&s, key(0, 0));
    let truncated = object_of(&s, key(0, 1));
    drop(s);
    let mut bytes = fs::read(&flipped).unwrap();
    bytes[format::HEADER_LEN + 100] ^= 0x01;
    fs::write(&flipped, &bytes).unwrap();
    let bytes = fs::read(&truncated).unwrap();
    fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();

    let (mut s, report) = SubmapStore::open(dir.path()).unwrap();
    assert_eq!(report.entries, 1);
    assert_eq!(report.quarantined.len(), 2, "{report:?}");
    assert!(
        report
            .quarantined
            .iter()
            .any(|q| q.reason.contains("checksum"))
    );
    assert!(
        report
            .quarantined
            .iter()
            .any(|q| q.reason.contains("length"))
    );
    let missing = s.missing();
    assert_eq!(missing.len(), 2);
    assert!(missing.contains(&MissingEntry {
        hash: content_hash(&payload(0)),
        key: Some(key(0, 0)),
    }));
    assert!(!flipped.exists() && report.quarantined.iter().all(|q| q.file.exists()));
    assert_eq!(s.get(key(0, 0)).unwrap(), None);
    assert_eq!(s.get(key(0, 2)).unwrap(), Some(payload(2)));
    // Fetched again from a peer: stored, no longer missing.
    s.put(key(0, 0), &payload(0)).unwrap();
    assert_eq!(s.missing().len(), 1);
    assert_eq!(s.get(key(0, 0)).unwrap(), Some(payload(0)));
}

/// Every kind of damage found at open: reported with file and reason, moved aside with
/// its bytes intact (nothing deleted), listed missing with the key its header claims; the
/// good entries still load.
#[test]
fn torn_flipped_truncated_and_garbage_entries_are_quarantined_and_the_rest_loads() {
    let dir = tempfile::tempdir().unwrap();
    let (mut s, _) = SubmapStore::open(dir.path()).unwrap();
    for i in 0..6 {
        s.put(key(2, i), &payload(i)).unwrap();
    }
    let paths: Vec<PathBuf> = (0..6).map(|i| object_of(&s, key(2, i))).collect();
    drop(s);
    let objects = dir.path().join("objects");
    let mut damaged: Vec<(PathBuf, Vec<u8>, &str)> = Vec::new();
    // Torn write: the rename landed but the tail of the data did not (zeros, same length).
    let mut torn = fs::read(&paths[0]).unwrap();
    let half = torn.len() / 2;
    torn[half..].fill(0);
    damaged.push((paths[0].clone(), torn, "checksum"));
    // A flipped payload byte.
    let mut flipped = fs::read(&paths[1]).unwrap();
    flipped[format::HEADER_LEN + 7] ^= 0x20;
    damaged.push((paths[1].clone(), flipped, "checksum"));
    // A flipped byte in the header's key (covered by the trailer since MSSTORE2).
    let mut header = fs::read(&paths[2]).unwrap();
    header[9] ^= 0x01;
    damaged.push((paths[2].clone(), header, "checksum"));
    // Truncated.
    let full = fs::read(&paths[3]).unwrap();
    damaged.push((paths[3].clone(), full[..full.len() - 40].to_vec(), "length"));
    for (path, bytes, _) in &damaged {
        fs::write(path, bytes).unwrap();
    }
    // Garbage under a valid name, an empty file, and a stray file.
    let garbage_name = objects.join(format!("{}.smap", hex(&[7u8; 32])));
    let garbage: Vec<u8> = (0..5000u32).map(|i| (i * 7919 % 251) as u8).collect();
    fs::write(&garbage_name, &garbage).unwrap();
    damaged.push((garbage_name, garbage, "magic"));
    let empty = objects.join(format!("{}.smap", hex(&[9u8; 32])));
    fs::write(&empty, b"").unwrap();
    damaged.push((empty, Vec::new(), "shorter"));
    let stray = objects.join("notes.txt");
    fs::write(&stray, b"hello").unwrap();
    damaged.push((stray, b"hello".to_vec(), "file name"));

    let (mut s, report) = SubmapStore::open(dir.path()).unwrap();
    assert_eq!(report.entries, 2, "{report:?}");
    assert_eq!(report.quarantined.len(), damaged.len(), "{report:?}");
    for (path, bytes, why) in &damaged {
        let name = path.file_name().unwrap();
        let q = report
            .quarantined
            .iter()
            .find(|q| q.file.file_name() == Some(name))
            .unwrap_or_else(|| panic!("{} not reported: {report:?}", path.display()));
        assert!(q.reason.contains(why), "{}: {}", path.display(), q.reason);
        assert!(q.file.starts_with(dir.path().join("quarantine")));
        assert_eq!(&fs::read(&q.file).unwrap(), bytes, "quarantined bytes kept");
        assert!(!path.exists());
    }
    // The claimed keys of the damaged sub-map entries are listed, to fetch again.
    let missing = s.missing();
    assert_eq!(missing.len(), 6, "{missing:?}");
    for i in [0, 1, 3] {
        assert!(missing.contains(&MissingEntry {
            hash: content_hash(&payload(i)),
            key: Some(key(2, i)),
        }));
    }
    assert_eq!(s.get(key(2, 4)).unwrap(), Some(payload(4)));
    assert_eq!(s.get(key(2, 5)).unwrap(), Some(payload(5)));
    assert_eq!(s.get(key(2, 1)).unwrap(), None);
    // Fetched again: stored again, and a reopen is clean.
    for i in 0..4 {
        s.put(key(2, i), &payload(i)).unwrap();
    }
    drop(s);
    let (s, report) = SubmapStore::open(dir.path()).unwrap();
    assert_eq!(report.entries, 6);
    assert!(report.quarantined.is_empty());
    assert_eq!(s.missing().len(), 0);
}

#[test]
fn corruption_after_open_is_caught_on_read() {
    let dir = tempfile::tempdir().unwrap();
    let (mut s, _) = SubmapStore::open(dir.path()).unwrap();
    s.put(key(4, 4), &payload(4)).unwrap();
    let path = object_of(&s, key(4, 4));
    let mut bytes = fs::read(&path).unwrap();
    let last = bytes.len() - 1;
    bytes[last] ^= 0xff;
    fs::write(&path, &bytes).unwrap();
    let err = s.get(key(4, 4)).unwrap_err();
    assert!(matches!(err, StoreError::Corrupt { .. }), "{err}");
    assert_eq!(s.missing().len(), 1);
    assert_eq!(s.get(key(4, 4)).unwrap(), None);
}

#[test]
fn leftovers_of_an_interrupted_write_are_removed_on_open() {
    let dir = tempfile::tempdir().unwrap();
    let (mut s, _) = SubmapStore::open(dir.path()).unwrap();
    s.put(key(0, 0), &payload(0)).unwrap();
    drop(s);
    // What a kill between create and rename leaves: a partial temp file.
    let full = format::encode(key(0, 1), &payload(1), &content_hash(&payload(1)));
    fs::write(
        dir.path().join("tmp").join("partial.tmp"),
        &full[..full.len() / 3],
    )
    .unwrap();
    let (s, report) = SubmapStore::open(dir.path()).unwrap();
    assert_eq!(report.temp_files_removed, 1);
    assert_eq!(report.entries, 1);
    assert!(s.missing().is_empty());
}

const CHILD_ENV: &str = "MESHSLAM_STORE_CHILD_DIR";

/// Not a test on its own: when the parent test runs this binary with `CHILD_ENV` set, it
/// writes entries until it is killed.
#[test]
fn child_writer() {
    let Ok(dir) = std::env::var(CHILD_ENV) else {
        return;
    };
    let (mut s, _) = SubmapStore::open(dir).unwrap();
    for i in 0.. {
        let big: Vec<u8> = (0..200_000u32).map(|b| (b ^ i) as u8).collect();
        s.put(key(9, i), &big).unwrap();
    }
}

#[test]
fn a_writer_killed_with_sigkill_leaves_only_whole_entries() {
    let dir = tempfile::tempdir().unwrap();
    let exe = std::env::current_exe().unwrap();
    let mut child = std::process::Command::new(exe)
        .args([
            "store::tests::child_writer",
            "--exact",
            "--nocapture",
            "--test-threads=1",
        ])
        .env(CHILD_ENV, dir.path())
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let objects = dir.path().join("objects");
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let n = fs::read_dir(&objects).map(|d| d.count()).unwrap_or(0);
        if n >= 5 {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "child wrote only {n} entries in 30 s"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap(); // SIGKILL on Unix
    child.wait().unwrap();
    let (mut s, report) = SubmapStore::open(dir.path()).unwrap();
    assert!(report.quarantined.is_empty(), "{report:?}");
    assert!(report.entries >= 5, "{report:?}");
    let keys: Vec<EntryKey> = s.index().keys().copied().collect();
    for k in keys {
        let expected: Vec<u8> = (0..200_000u32).map(|b| (b ^ k.index) as u8).collect();
        assert_eq!(s.get(k).unwrap(), Some(expected));
    }
    assert!(
        fs::read_dir(dir.path().join("tmp"))
            .unwrap()
            .next()
            .is_none()
    );
}
