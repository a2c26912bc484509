//! Sub-map sizes on the wire for real data: sub-maps built from the Intel lab log
//! (meshslam-slam's grid and ray insertion, 90 scans a sub-map as local SLAM cuts them,
//! raw odometry poses, so walls are a little thicker than after SLAM: a conservative
//! figure), quantised and compressed exactly as `meshslam_wire::split` sends them.
//! `cargo run --release -p meshslam-wire --example real_submaps`
//! (reads `$MESHSLAM_DATASETS` or `../shared/datasets`).

use std::io::Read;
use std::path::PathBuf;

use anyhow::{Context, bail};
use meshslam_slam::Pose2;
use meshslam_slam::grid::{CellIndex, InsertionModel};
use meshslam_slam::scan::{RangeScan, ScanOptions};
use meshslam_slam::sensor::LaserScanInput;
use meshslam_slam::submap::{Submap as SlamSubmap, SubmapIndex};
use meshslam_wire::chunking::{DEFAULT_CHUNK_BYTES, quantise_log_odds};
use meshslam_wire::{RobotId, Submap, SubmapGeometry, SubmapId, split};

const SCANS_PER_SUBMAP: usize = 90;
const RESOLUTION_M: f64 = 0.05;

fn datasets_dir() -> Option<PathBuf> {
    if let Some(d) = std::env::var_os("MESHSLAM_DATASETS") {
        return Some(PathBuf::from(d));
    }
    let manifest = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let root = manifest
        .ancestors()
        .find(|d| d.join("Cargo.lock").is_file())?;
    Some(root.join("../shared/datasets"))
}

/// `(pose, ranges)` of every FLASER line (pose = the odometry fields after the ranges).
fn flaser(text: &str) -> anyhow::Result<Vec<(Pose2, Vec<f32>)>> {
    let mut out = Vec::new();
    for (no, line) in text.lines().enumerate() {
        let Some(rest) = line.strip_prefix("FLASER ") else {
            continue;
        };
        let f: Vec<&str> = rest.split_ascii_whitespace().collect();
        let n: usize = f.first().context("no count")?.parse()?;
        let num = |i: usize| -> anyhow::Result<f64> {
            f.get(i)
                .with_context(|| format!("line {}: field {i} missing", no + 1))?
                .parse::<f64>()
                .with_context(|| format!("line {}: field {i}", no + 1))
        };
        let ranges = (1..=n)
            .map(|i| num(i).map(|r| r as f32))
            .collect::<Result<_, _>>()?;
        let pose = Pose2::new(num(n + 1)?, num(n + 2)?, num(n + 3)?);
        out.push((pose, ranges));
    }
    Ok(out)
}

fn main() -> anyhow::Result<()> {
    let Some(dir) = datasets_dir() else {
        bail!("datasets folder not found (set MESHSLAM_DATASETS)");
    };
    let path = dir.join("intel/intel.from-bag.log.gz");
    let mut text = String::new();
    flate2::read::GzDecoder::new(
        std::fs::File::open(&path).with_context(|| path.display().to_string())?,
    )
    .read_to_string(&mut text)?;
    let scans = flaser(&text)?;
    let model = InsertionModel::default();
    let options = ScanOptions::default();
    println!(
        "| sub-map | scans | grid cells | known cells | compressed bytes | ratio | chunks of 8 KiB |"
    );
    println!("|---|---:|---:|---:|---:|---:|---:|");
    let (mut total_cells, mut total_bytes) = (0u64, 0u64);
    let mut count = 0u32;
    let (mut alt9, mut alt_delta) = (0u64, 0u64);
    for (k, group) in scans.chunks(SCANS_PER_SUBMAP).take(40).enumerate() {
        let anchor = group[0].0;
        let mut sm = SlamSubmap::new(SubmapIndex(k as u32), anchor, RESOLUTION_M, 4096);
        for (pose, ranges) in group {
            let input = LaserScanInput {
                stamp_ns: 0,
                angle_min_rad: -std::f64::consts::FRAC_PI_2,
                angle_increment_rad: 1f64.to_radians(),
                range_max_m: 81.0,
                ranges_m: ranges.clone(),
                robot_from_laser: Pose2::IDENTITY,
            };
            sm.insert_scan(pose, &RangeScan::from_input(&input, &options), &model);
        }
        let b = sm.grid.bounds();
        let (w, h) = (b.width(), b.height());
        let mut cells = Vec::with_capacity((w * h) as usize);
        for y in b.min.y..=b.max.y {
            for x in b.min.x..=b.max.x {
                cells.push(quantise_log_odds(sm.grid.log_odds(CellIndex::new(x, y))));
            }
        }
        let known = cells.iter().filter(|&&c| c != 0).count();
        let geometry = SubmapGeometry {
            anchor_x_m: anchor.x_m as f32,
            anchor_y_m: anchor.y_m as f32,
            anchor_theta_rad: anchor.theta_rad as f32,
            origin_x_m: (f64::from(b.min.x) * RESOLUTION_M) as f32,
            origin_y_m: (f64::from(b.min.y) * RESOLUTION_M) as f32,
            resolution_m: RESOLUTION_M as f32,
            width: w,
            height: h,
        };
        let id = SubmapId {
            robot: RobotId(1),
            seq: k as u32,
        };
        // Alternatives considered for the cell coding (not on the wire): DEFLATE level 9,
        // and a PNG-style "difference from the left neighbour" filter before DEFLATE.
        let raw: Vec<u8> = cells.iter().map(|&c| c.to_ne_bytes()[0]).collect();
        let level9 = miniz_oxide::deflate::compress_to_vec(&raw, 9).len();
        let filtered: Vec<u8> = raw
            .iter()
            .enumerate()
            .map(|(i, &c)| {
                let left = if i % w as usize == 0 { 0 } else { raw[i - 1] };
                c.wrapping_sub(left)
            })
            .collect();
        let left_delta = miniz_oxide::deflate::compress_to_vec(&filtered, 6).len();
        alt9 += level9 as u64;
        alt_delta += left_delta as u64;
        let wire = Submap::new(id, geometry, cells)?;
        let chunks = split(&wire, DEFAULT_CHUNK_BYTES)?;
        let bytes: usize = chunks.iter().map(|c| c.cells.len()).sum();
        let n_cells = u64::from(w) * u64::from(h);
        println!(
            "| {k} | {} | {n_cells} ({w} x {h}) | {known} | {bytes} | {:.1}x | {} |",
            group.len(),
            n_cells as f64 / bytes as f64,
            chunks.len()
        );
        total_cells += n_cells;
        total_bytes += bytes as u64;
        count += 1;
    }
    println!(
        "\n{count} sub-maps: mean {:.0} cells -> {:.0} compressed bytes ({:.1}x)",
        total_cells as f64 / f64::from(count),
        total_bytes as f64 / f64::from(count),
        total_cells as f64 / total_bytes as f64
    );
    println!(
        "alternatives: DEFLATE level 9 {:.0} bytes; left-delta filter + level 6 {:.0} bytes",
        alt9 as f64 / f64::from(count),
        alt_delta as f64 / f64::from(count)
    );
    Ok(())
}
