//! map_server files: round trips through PNG and PGM, the formats other tools write, and
//! malformed files giving errors that name the file and the key or line.

use std::path::Path;

use meshslam_sim::world::map_server::{self, ImageFormat, MapServerError};
use meshslam_sim::world::{Cell, Marks, Site, World, load_site, save_site};
use meshslam_slam::Pose2;

fn sample_world() -> World {
    let mut w = World::new(0.05, -1.5, 2.25, 7, 5, Cell::Free).unwrap();
    w.fill_cells(0, 0, 7, 1, Cell::Wall);
    w.set_cell(3, 2, Cell::Rubble);
    w.set_cell(6, 4, Cell::Unknown);
    w.set_cell(0, 4, Cell::Wall);
    w
}

#[test]
fn round_trip_through_png_and_pgm() {
    let dir = tempfile::tempdir().unwrap();
    let world = sample_world();
    for format in [ImageFormat::Png, ImageFormat::Pgm] {
        let yaml = map_server::write(dir.path(), "map", &world, format).unwrap();
        let back = map_server::read(&yaml).unwrap();
        assert_eq!(back, world, "{format:?}");
    }
}

fn write(dir: &Path, name: &str, bytes: &[u8]) -> std::path::PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, bytes).unwrap();
    p
}

#[test]
fn reads_ascii_pgm_negate_and_raw_mode_like_map_server() {
    let dir = tempfile::tempdir().unwrap();
    // 3 x 2, top row first: free, occupied, unknown / occupied(rubble), free, free.
    write(
        dir.path(),
        "a.pgm",
        b"P2\n# made by hand\n3 2\n255\n254 0 205\n64 254 255\n",
    );
    let yaml = write(
        dir.path(),
        "a.yaml",
        b"image: a.pgm\nresolution: 0.1\norigin: [1.0, 2.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n",
    );
    let w = map_server::read(&yaml).unwrap();
    assert_eq!((w.width(), w.height(), w.origin_m()), (3, 2, [1.0, 2.0]));
    assert_eq!(
        w.cells(),
        &[
            Cell::Rubble,
            Cell::Free,
            Cell::Free,
            Cell::Free,
            Cell::Wall,
            Cell::Unknown
        ]
    );
    // negate: 1 flips the meaning of grey values.
    let yaml = write(
        dir.path(),
        "n.yaml",
        b"image: a.pgm\nresolution: 0.1\norigin: [0, 0, 0]\nnegate: 1\n",
    );
    let w = map_server::read(&yaml).unwrap();
    assert_eq!(w.cell(1, 1), Cell::Free, "0 negated is free");
    assert_eq!(w.cell(0, 1), Cell::Wall, "254 negated is occupied");
    // raw: values are percent occupancy.
    write(dir.path(), "r.pgm", b"P2 3 1 255 0 100 255");
    let yaml = write(
        dir.path(),
        "r.yaml",
        b"image: r.pgm\nmode: raw\nresolution: 0.1\norigin:\n  - 0\n  - 0\n  - 0\n",
    );
    let w = map_server::read(&yaml).unwrap();
    assert_eq!(w.cells(), &[Cell::Free, Cell::Wall, Cell::Unknown]);
    // 16-bit binary PGM.
    let mut p5 = b"P5 2 1 65535\n".to_vec();
    p5.extend([0xff, 0xfe, 0x00, 0x00]);
    write(dir.path(), "b.pgm", &p5);
    let yaml = write(
        dir.path(),
        "b.yaml",
        b"image: b.pgm\nresolution: 1\norigin: [0, 0, 0]\n",
    );
    assert_eq!(
        map_server::read(&yaml).unwrap().cells(),
        &[Cell::Free, Cell::Wall]
    );
}

/// The error for a YAML body next to a valid 2 x 1 PGM.
fn yaml_error(body: &str) -> (MapServerError, String) {
    let dir = tempfile::tempdir().unwrap();
    write(dir.path(), "m.pgm", b"P5 2 1 255\n\x00\xfe");
    let yaml = write(dir.path(), "m.yaml", body.as_bytes());
    let e = map_server::read(&yaml).unwrap_err();
    let text = e.to_string();
    assert!(text.contains("m.yaml"), "names the file: {text}");
    (e, text)
}

#[test]
fn malformed_yaml_is_a_clear_error() {
    let ok = "image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n";
    assert!(
        yaml_error(&ok.replace("m.pgm", "m.pgm\nimage: x.pgm"))
            .1
            .contains(":2: duplicate key `image`")
    );
    let (_, t) = yaml_error("resolution: 0.05\norigin: [0, 0, 0]\n");
    assert!(t.contains("key `image`: missing"), "{t}");
    let (_, t) = yaml_error(&ok.replace("0.05", "fast"));
    assert!(
        t.contains("key `resolution`: `fast` is not a finite number"),
        "{t}"
    );
    let (_, t) = yaml_error(&ok.replace("0.05", "-1"));
    assert!(t.contains("key `resolution`: must be > 0"), "{t}");
    let (_, t) = yaml_error(&ok.replace("[0, 0, 0]", "[0, 0]"));
    assert!(t.contains("key `origin`: expected 3 numbers"), "{t}");
    let (_, t) = yaml_error(&ok.replace("[0, 0, 0]", "[0, 0, 0.5]"));
    assert!(t.contains("key `origin`: yaw 0.5 is not supported"), "{t}");
    let (_, t) = yaml_error(&format!("{ok}mode: fancy\n"));
    assert!(t.contains("key `mode`"), "{t}");
    let (_, t) = yaml_error(&format!("{ok}negate: 2\n"));
    assert!(t.contains("key `negate`"), "{t}");
    let (_, t) = yaml_error(&format!("{ok}free_thresh: 0.9\n"));
    assert!(
        t.contains("key `free_thresh`: 0.9 must be below occupied_thresh"),
        "{t}"
    );
    let (e, t) = yaml_error(&format!("{ok}  nested: 1\n"));
    assert!(matches!(e, MapServerError::Yaml { line: 4, .. }), "{t}");
}

#[test]
fn malformed_images_are_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let yaml = write(
        dir.path(),
        "m.yaml",
        b"image: m.pgm\nresolution: 1\norigin: [0, 0, 0]\n",
    );
    let t = map_server::read(&yaml).unwrap_err().to_string();
    assert!(t.contains("m.pgm") && t.contains("No such file"), "{t}");
    for (bytes, what) in [
        (&b"P5 4 4 255\n\x00\x00"[..], "truncated"),
        (b"P5 4 x 255\n", "bad height"),
        (b"P5 4 4 0\n", "maxval 0"),
        (b"P2 2 1 255 7", "pixel 1 of 2 missing"),
        (b"GIF89a", "not a PNG or a PGM"),
        (b"\x89PNG\r\n\x1a\nbroken", "PNG"),
    ] {
        write(dir.path(), "m.pgm", bytes);
        let t = map_server::read(&yaml).unwrap_err().to_string();
        assert!(t.contains("m.pgm") && t.contains(what), "{what}: {t}");
    }
}

#[test]
fn a_site_round_trips_with_its_sidecar_and_a_bad_sidecar_names_the_line() {
    let dir = tempfile::tempdir().unwrap();
    let mut marks = Marks::home_only(Pose2::new(-1.3, 2.4, 0.0));
    marks.docks.push(Pose2::new(-1.4, 2.4, 0.0));
    let site = Site {
        name: "tiny".into(),
        generated: None,
        world: sample_world(),
        marks,
    };
    let yaml = save_site(dir.path(), "tiny", &site).unwrap();
    assert_eq!(load_site(&yaml).unwrap(), site);

    let toml_path = dir.path().join("tiny.toml");
    let text = std::fs::read_to_string(&toml_path).unwrap();
    std::fs::write(&toml_path, format!("{text}\n[marks.extra]\nx = 1\n")).unwrap();
    let t = load_site(&yaml).unwrap_err().to_string();
    assert!(
        t.contains("tiny.toml") && t.contains("line") && t.contains("extra"),
        "{t}"
    );
    std::fs::write(&toml_path, text.replace("x_m = -1.3", "x_m = 40.0")).unwrap();
    let t = load_site(&yaml).unwrap_err().to_string();
    assert!(
        t.contains("marks.home") && t.contains("outside the map"),
        "{t}"
    );

    // A plain ROS map without a sidecar still loads, with a home on a free cell.
    std::fs::remove_file(&toml_path).unwrap();
    let plain = load_site(&yaml).unwrap();
    assert_eq!(plain.name, "tiny");
    let h = plain.marks.home;
    assert_eq!(plain.world.cell_at_m(h.x_m, h.y_m), Cell::Free);
}
