//! Best-of-N timing of the codec, for machines where other jobs compete for the CPU (the
//! minimum over many batches is what the code costs when it gets a core; criterion's
//! mean also measures the neighbours). `cargo run --release -p meshslam-wire --example
//! codec_best_of`. The criterion bench is `benches/codec.rs`.

use std::hint::black_box;
use std::time::Instant;

use meshslam_wire::msg::submap::MAX_CHUNK_CELL_BYTES;
use meshslam_wire::*;

/// Nanoseconds per call: the fastest of `batches` batches of `per_batch` calls.
fn best_ns(batches: u32, per_batch: u32, mut f: impl FnMut()) -> f64 {
    (0..batches)
        .map(|_| {
            let t = Instant::now();
            for _ in 0..per_batch {
                f();
            }
            t.elapsed().as_nanos() as f64 / f64::from(per_batch)
        })
        .fold(f64::INFINITY, f64::min)
}

fn main() -> Result<(), WireError> {
    let stamp_ns = 1_765_650_000_123_456_789;
    let scan = Envelope::new(
        NodeId::Robot(RobotId(3)),
        1000,
        stamp_ns,
        samples::laser_scan_181(),
    );
    let submap = samples::submap_10k();
    let chunks = split(&submap, MAX_CHUNK_CELL_BYTES)?;
    let chunk = Envelope::new(NodeId::Robot(RobotId(3)), 17, stamp_ns, chunks[0].clone());
    let scan_bytes = encode(&scan)?;
    let chunk_bytes = encode(&chunk)?;
    println!("| operation | bytes | best of 300 x 200, ns/op |");
    println!("|---|---:|---:|");
    let row = |what: &str, bytes: usize, ns: f64| println!("| {what} | {bytes} | {ns:.0} |");
    row(
        "scan_181 encode",
        scan_bytes.len(),
        best_ns(300, 200, || drop(black_box(encode(black_box(&scan))))),
    );
    row(
        "scan_181 decode",
        scan_bytes.len(),
        best_ns(300, 200, || {
            drop(black_box(decode::<LaserScan>(black_box(&scan_bytes))))
        }),
    );
    row(
        "submap_10k chunk encode",
        chunk_bytes.len(),
        best_ns(300, 200, || drop(black_box(encode(black_box(&chunk))))),
    );
    row(
        "submap_10k chunk decode",
        chunk_bytes.len(),
        best_ns(300, 200, || {
            drop(black_box(decode::<SubmapChunk>(black_box(&chunk_bytes))))
        }),
    );
    row(
        "submap_10k split (deflate + SHA-256)",
        chunk_bytes.len(),
        best_ns(30, 10, || {
            drop(black_box(split(black_box(&submap), MAX_CHUNK_CELL_BYTES)))
        }),
    );
    row(
        "submap_10k reassemble (inflate + SHA-256)",
        chunk_bytes.len(),
        best_ns(30, 20, || drop(black_box(reassemble(black_box(&chunks))))),
    );
    Ok(())
}
