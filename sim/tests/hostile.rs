//! Hostile input (issue 8): every reader of outside data, fed random and mutated inputs,
//! returns an error instead of panicking and never allocates by an untrusted count.
//!
//! Case counts: 100 000 where one case costs microseconds (the ROS 1 message decoders, the
//! agent store's entry format); fewer where a case parses a whole file (CARMEN text 20 000,
//! configs and scenarios 10 000 each, map_server YAML + image through real files 3 000, ROS
//! bag containers through real files 300). The wire decoder has its own 2 x 100 000 cases
//! in crates/wire/tests/wire.rs. Longer runs: the cargo-fuzz targets in fuzz/.

use std::io::Cursor;
use std::path::{Path, PathBuf};

use meshslam_agent::store::format as store_format;
use meshslam_sim::dataset::{ReadOptions, carmen, ros1, rosbag};
use meshslam_sim::scenario::Scenario;
use meshslam_sim::world::{Cell, World, map_server};
use proptest::prelude::*;
use proptest::test_runner::{Config, TestRng, TestRunner};

// ---------------------------------------------------------------- mutations

/// One edit of a valid input.
#[derive(Debug, Clone)]
enum Mutation {
    /// XOR one byte (position taken modulo the length).
    Flip(usize, u8),
    Truncate(usize),
    Insert(usize, Vec<u8>),
    Remove(usize, usize),
    /// Overwrite a run with one byte (0x00, 0xff, '9', ' ', '\n' give huge numbers,
    /// overlong varints, merged tokens, split lines).
    Fill(usize, usize, u8),
    /// Duplicate a slice of the input elsewhere.
    Repeat(usize, usize, usize),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    prop_oneof![
        (any::<usize>(), 1..=255u8).prop_map(|(at, x)| Mutation::Flip(at, x)),
        any::<usize>().prop_map(Mutation::Truncate),
        (
            any::<usize>(),
            proptest::collection::vec(any::<u8>(), 1..16)
        )
            .prop_map(|(at, b)| Mutation::Insert(at, b)),
        (any::<usize>(), 1..32usize).prop_map(|(at, n)| Mutation::Remove(at, n)),
        (
            any::<usize>(),
            1..12usize,
            prop_oneof![
                Just(0u8),
                Just(0xff),
                Just(b'9'),
                Just(b' '),
                Just(b'\n'),
                any::<u8>()
            ]
        )
            .prop_map(|(at, n, b)| Mutation::Fill(at, n, b)),
        (any::<usize>(), 1..64usize, any::<usize>())
            .prop_map(|(from, n, to)| Mutation::Repeat(from, n, to)),
    ]
}

fn mutations() -> impl Strategy<Value = Vec<Mutation>> {
    proptest::collection::vec(mutation(), 1..6)
}

fn apply(base: &[u8], edits: &[Mutation]) -> Vec<u8> {
    let mut m = base.to_vec();
    for edit in edits {
        let len = m.len();
        let at = |i: usize| if len == 0 { 0 } else { i % len };
        match edit {
            Mutation::Flip(i, x) if len > 0 => m[at(*i)] ^= x,
            Mutation::Truncate(i) => m.truncate(at(*i)),
            Mutation::Insert(i, bytes) => {
                let p = if len == 0 { 0 } else { i % (len + 1) };
                m.splice(p..p, bytes.iter().copied());
            }
            Mutation::Remove(i, n) if len > 0 => {
                let p = at(*i);
                m.drain(p..(p + n).min(len));
            }
            Mutation::Fill(i, n, b) if len > 0 => {
                let p = at(*i);
                m[p..(p + n).min(len)].fill(*b);
            }
            Mutation::Repeat(from, n, to) if len > 0 => {
                let p = at(*from);
                let slice = m[p..(p + n).min(len)].to_vec();
                let q = to % (len + 1);
                m.splice(q..q, slice);
            }
            _ => {}
        }
    }
    m
}

/// A seeded runner: the same cases on every run (CI stays reproducible; the fuzz targets
/// explore further).
fn runner(cases: u32) -> TestRunner {
    let config = Config {
        cases,
        failure_persistence: None,
        ..Config::default()
    };
    let rng = TestRng::deterministic_rng(config.rng_algorithm);
    TestRunner::new_with_rng(config, rng)
}

fn datasets_dir() -> Option<PathBuf> {
    let dir = std::env::var_os("MESHSLAM_DATASETS")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../../shared/datasets"));
    dir.is_dir().then_some(dir)
}

// ---------------------------------------------------------------- ROS 1 messages

struct Ros1(Vec<u8>);

impl Ros1 {
    fn header(mut self, seq: u32) -> Self {
        self.0.extend(seq.to_le_bytes());
        self.0.extend(100u32.to_le_bytes());
        self.0.extend(5u32.to_le_bytes());
        self.string("laser")
    }
    fn string(mut self, s: &str) -> Self {
        self.0.extend((s.len() as u32).to_le_bytes());
        self.0.extend(s.as_bytes());
        self
    }
    fn f32s(mut self, v: &[f32]) -> Self {
        for x in v {
            self.0.extend(x.to_le_bytes());
        }
        self
    }
    fn f64s(mut self, v: &[f64]) -> Self {
        for x in v {
            self.0.extend(x.to_le_bytes());
        }
        self
    }
    fn len(mut self, n: u32) -> Self {
        self.0.extend(n.to_le_bytes());
        self
    }
}

fn laser_scan_bytes() -> Vec<u8> {
    let ranges: Vec<f32> = (0..180).map(|i| 1.0 + i as f32 * 0.01).collect();
    Ros1(Vec::new())
        .header(7)
        .f32s(&[-1.57, 1.57, 0.0175, 0.0, 0.1, 0.1, 30.0])
        .len(180)
        .f32s(&ranges)
        .len(0)
        .0
}

fn odometry_bytes() -> Vec<u8> {
    let mut pose = vec![1.0, 2.0, 0.0, 0.0, 0.0, 0.0, 1.0];
    pose.extend([0.0; 36]);
    let mut twist = vec![0.1; 6];
    twist.extend([0.0; 36]);
    Ros1(Vec::new())
        .header(3)
        .string("base_link")
        .f64s(&pose)
        .f64s(&twist)
        .0
}

fn tf_bytes() -> Vec<u8> {
    let mut b = Ros1(Vec::new()).len(2);
    for child in ["base_link", "laser"] {
        b = b
            .header(1)
            .string(child)
            .f64s(&[0.1, 0.0, 0.2, 0.0, 0.0, 0.0, 1.0]);
    }
    b.0
}

fn decode_ros1(bytes: &[u8]) {
    let _ = ros1::decode_laser_scan(bytes);
    let _ = ros1::decode_odometry(bytes);
    let _ = ros1::decode_tf_message(bytes);
}

#[test]
fn ros1_message_decoders_reject_random_and_mutated_bytes() {
    let bases = [laser_scan_bytes(), odometry_bytes(), tf_bytes()];
    // The bases are valid, or the mutations below would test nothing.
    ros1::decode_laser_scan(&bases[0]).unwrap();
    ros1::decode_odometry(&bases[1]).unwrap();
    ros1::decode_tf_message(&bases[2]).unwrap();
    runner(100_000)
        .run(&proptest::collection::vec(any::<u8>(), 0..600), |bytes| {
            decode_ros1(&bytes);
            Ok(())
        })
        .unwrap();
    runner(100_000)
        .run(&(0..bases.len(), mutations()), |(i, edits)| {
            decode_ros1(&apply(&bases[i], &edits));
            Ok(())
        })
        .unwrap();
    // Huge counts in a tiny message: an error, not an allocation of the count.
    for count in [u32::MAX, 1 << 30, 1 << 20] {
        let scan = Ros1(Vec::new()).header(1).f32s(&[0.0; 7]).len(count).0;
        assert!(ros1::decode_laser_scan(&scan).is_err());
        assert!(ros1::decode_tf_message(&count.to_le_bytes()).is_err());
    }
}

// ---------------------------------------------------------------- ROS bag containers

fn read_bag_bytes(dir: &Path, bytes: &[u8]) {
    let p = dir.join("hostile.bag");
    std::fs::write(&p, bytes).unwrap();
    if let Err(e) = rosbag::read_bag(&p, ReadOptions::default()) {
        assert!(e.to_string().contains("hostile.bag"), "{e}");
    }
    let skip = ReadOptions {
        skip_malformed: true,
        ..ReadOptions::default()
    };
    let _ = rosbag::read_bag(&p, skip);
}

#[test]
fn ros_bag_reader_rejects_random_and_mutated_containers() {
    let dir = tempfile::tempdir().unwrap();
    // Without the data set: a bag magic followed by garbage (the header check and the
    // record parser).
    runner(100)
        .run(&proptest::collection::vec(any::<u8>(), 0..2048), |tail| {
            let mut bytes = b"#ROSBAG V2.0\n".to_vec();
            bytes.extend(tail);
            read_bag_bytes(dir.path(), &bytes);
            Ok(())
        })
        .unwrap();
    let Some(datasets) = datasets_dir() else {
        eprintln!("SKIP mutated real bag: no data sets (MESHSLAM_DATASETS)");
        return;
    };
    let Ok(real) = std::fs::read(datasets.join("intel/intel.orig.bag")) else {
        eprintln!("SKIP mutated real bag: intel/intel.orig.bag missing");
        return;
    };
    // The first 64 KiB: the bag header record, connection records and the first chunk(s).
    let prefix = &real[..real.len().min(64 * 1024)];
    runner(300)
        .run(&mutations(), |edits| {
            read_bag_bytes(dir.path(), &apply(prefix, &edits));
            Ok(())
        })
        .unwrap();
}

// ---------------------------------------------------------------- CARMEN

fn carmen_sample() -> String {
    let ranges: Vec<String> = (0..180)
        .map(|i| format!("{:.2}", 1.0 + i as f32 * 0.01))
        .collect();
    let mut text = String::from("# log\nPARAM robot_frontlaser_offset 0.2 1.0 host 1.0\n");
    for k in 0..3 {
        text += &format!(
            "FLASER 180 {} 0.0 0.0 0.0 {k}.0 0.0 0.0 10{k}.5 host 0.1\n",
            ranges.join(" ")
        );
        text += &format!("ODOM {k}.0 0.0 0.0 0.1 0.0 0.0 10{k}.4 host 0.1\n");
    }
    text += "ROBOTLASER1 0 -1.57 3.14 0.0175 30.0 0.01 0 3 1.0 2.0 3.0 0 0.0 0.0 0.0 1.0 2.0 0.1 0.0 0.0 0.5 0.5 0.1 104.0 host 0.1\n";
    text += "RAWLASER1 0 -1.57 3.14 0.0175 30.0 0.01 0 2 1.0 2.0 0 105.0 host 0.1\n";
    text
}

fn parse_carmen(bytes: &[u8]) {
    let path = Path::new("hostile.clf");
    for skip_malformed in [false, true] {
        let options = ReadOptions {
            skip_malformed,
            ..ReadOptions::default()
        };
        if let Err(e) = carmen::parse_carmen(Cursor::new(bytes), path, options) {
            assert!(e.to_string().contains("hostile.clf"), "{e}");
        }
    }
}

#[test]
fn carmen_reader_rejects_random_and_mutated_logs() {
    let sample = carmen_sample();
    carmen::parse_carmen(
        Cursor::new(sample.as_bytes()),
        Path::new("sample.clf"),
        ReadOptions::default(),
    )
    .unwrap();
    let mut bases = vec![sample.into_bytes()];
    if let Some(real) =
        datasets_dir().and_then(|d| std::fs::read(d.join("mit-csail/mit-csail.clf")).ok())
    {
        bases.push(real[..real.len().min(32 * 1024)].to_vec());
    } else {
        eprintln!("SKIP mutated real CARMEN log: no data sets");
    }
    let token = prop_oneof![
        Just("FLASER".to_owned()),
        Just("ODOM".to_owned()),
        Just("ROBOTLASER1".to_owned()),
        Just("RAWLASER2".to_owned()),
        Just("PARAM".to_owned()),
        Just("robot_frontlaser_offset".to_owned()),
        Just("99999999999999999999".to_owned()),
        Just("4294967296".to_owned()),
        Just("-1".to_owned()),
        Just("nan".to_owned()),
        Just("inf".to_owned()),
        Just("1e308".to_owned()),
        Just("\n".to_owned()),
        any::<f64>().prop_map(|v| v.to_string()),
        "[a-z0-9.]{1,6}",
    ];
    runner(10_000)
        .run(&proptest::collection::vec(token, 0..60), |tokens| {
            parse_carmen(tokens.join(" ").as_bytes());
            Ok(())
        })
        .unwrap();
    runner(10_000)
        .run(&(0..bases.len(), mutations()), |(i, edits)| {
            parse_carmen(&apply(&bases[i], &edits));
            Ok(())
        })
        .unwrap();
}

// ---------------------------------------------------------------- map_server YAML + image

#[test]
fn map_server_reader_rejects_random_and_mutated_maps() {
    let dir = tempfile::tempdir().unwrap();
    let mut world = World::new(0.05, -1.0, -2.0, 24, 16, Cell::Free).unwrap();
    for x in 0..24 {
        world.set_cell(x, 0, Cell::Wall);
    }
    let yaml_path =
        map_server::write(dir.path(), "base", &world, map_server::ImageFormat::Pgm).unwrap();
    map_server::read(&yaml_path).unwrap();
    let yaml = std::fs::read(&yaml_path).unwrap();
    let pgm = std::fs::read(dir.path().join("base.pgm")).unwrap();
    let case = dir.path().join("case.yaml");
    let read = |yaml: &[u8], image: &[u8]| {
        // The YAML names base.pgm; the mutated image is written there.
        std::fs::write(&case, yaml).unwrap();
        std::fs::write(dir.path().join("base.pgm"), image).unwrap();
        // Errors name a file: the YAML, the image, or the (mutated) image name it gives.
        if let Err(e) = map_server::read(&case) {
            let msg = e.to_string();
            assert!(msg.contains('/'), "{msg}");
        }
    };
    runner(1_000)
        .run(&mutations(), |edits| {
            read(&apply(&yaml, &edits), &pgm);
            Ok(())
        })
        .unwrap();
    runner(1_000)
        .run(&mutations(), |edits| {
            read(&yaml, &apply(&pgm, &edits));
            Ok(())
        })
        .unwrap();
    // Hostile headers: huge sizes in a tiny file give an error, not a huge allocation.
    let headers = prop_oneof![
        Just("P5".to_owned()),
        Just("P2".to_owned()),
        (any::<u64>(), any::<u64>(), 0..70_000u32)
            .prop_map(|(w, h, m)| format!("P5 {w} {h} {m}\n")),
        (any::<u32>(), any::<u32>(), 0..70_000u32)
            .prop_map(|(w, h, m)| format!("P2\n# c\n{w} {h}\n{m}\n1 2 3")),
        (1..100_000u32, 1..100_000u32).prop_map(|(w, h)| format!("P5 {w} {h} 65535\n\0\0")),
    ];
    runner(1_000)
        .run(&headers, |header| {
            read(&yaml, header.as_bytes());
            Ok(())
        })
        .unwrap();
}

// ---------------------------------------------------------------- configs and scenarios

fn config_bases() -> Vec<String> {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let mut bases = vec![
        meshslam_relay::layers::to_toml(&meshslam_agent::AgentConfig::default()).unwrap(),
        meshslam_relay::layers::to_toml(&meshslam_relay::RelayConfig::default()).unwrap(),
    ];
    for entry in std::fs::read_dir(root.join("deploy/examples")).unwrap() {
        let p = entry.unwrap().path();
        if p.extension().is_some_and(|e| e == "toml") {
            bases.push(std::fs::read_to_string(p).unwrap());
        }
    }
    bases
}

#[test]
fn config_parsers_reject_random_and_mutated_files() {
    let bases = config_bases();
    let path = Path::new("hostile.toml");
    let check = |text: &str| {
        match meshslam_relay::layers::parse_str::<meshslam_agent::AgentConfig>(text, path) {
            Ok(c) => {
                let _ = c.validate();
            }
            Err(e) => assert!(e.to_string().contains("hostile.toml"), "{e}"),
        }
        if let Ok(c) = meshslam_relay::layers::parse_str::<meshslam_relay::RelayConfig>(text, path)
        {
            let _ = c.validate();
        }
    };
    runner(10_000)
        .run(&(0..bases.len(), mutations()), |(i, edits)| {
            check(&String::from_utf8_lossy(&apply(
                bases[i].as_bytes(),
                &edits,
            )));
            Ok(())
        })
        .unwrap();
    runner(2_000)
        .run(&"[\\[\\]a-z_=\"0-9.\n -]{0,200}", |text| {
            check(&text);
            Ok(())
        })
        .unwrap();
}

#[test]
fn scenario_parser_rejects_random_and_mutated_scripts() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let base = std::fs::read_to_string(root.join("scenarios/cut-partition-heal.toml")).unwrap();
    let nodes: Vec<String> = ["robot-1", "robot-2", "robot-3", "relay-1", "console-0"]
        .map(str::to_owned)
        .to_vec();
    Scenario::parse("base.toml", &base, &nodes).unwrap();
    runner(10_000)
        .run(&mutations(), |edits| {
            let text = String::from_utf8_lossy(&apply(base.as_bytes(), &edits)).into_owned();
            if let Err(e) = Scenario::parse("hostile.toml", &text, &nodes) {
                assert!(e.to_string().contains("hostile.toml"), "{e}");
            }
            Ok(())
        })
        .unwrap();
}

// ---------------------------------------------------------------- the agent's store files

#[test]
fn store_entry_format_rejects_random_and_mutated_files() {
    let payload: Vec<u8> = (0..300u32).map(|i| (i * 7) as u8).collect();
    let hash = store_format::content_hash(&payload);
    let key = store_format::EntryKey { robot: 3, index: 9 };
    let entry = store_format::encode(key, &payload, &hash);
    assert_eq!(
        store_format::decode(&entry, &hash).unwrap(),
        (key, payload.clone())
    );
    runner(100_000)
        .run(&proptest::collection::vec(any::<u8>(), 0..400), |bytes| {
            assert!(store_format::decode(&bytes, &hash).is_err());
            let _ = store_format::peek_key(&bytes);
            Ok(())
        })
        .unwrap();
    runner(100_000)
        .run(&mutations(), |edits| {
            let bytes = apply(&entry, &edits);
            // Accepted only when unchanged in substance: any accepted file holds exactly
            // the stored sub-map (the checksum and the name both match).
            if let Ok(got) = store_format::decode(&bytes, &hash) {
                assert_eq!(got.1, payload);
            }
            let _ = store_format::peek_key(&bytes);
            Ok(())
        })
        .unwrap();
    assert!(store_format::parse_hex(&"g".repeat(64)).is_none());
}
