//! Encode/decode cost of the two heavy messages: a 181-beam scan and a 10 000-cell
//! sub-map chunk, plus the sub-map split (deflate + SHA-256) and reassembly (inflate +
//! SHA-256). `cargo bench -p meshslam-wire --bench codec`.

// A bench whose fixed input does not encode must stop loudly, not measure nothing.
#![allow(clippy::expect_used)]

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use meshslam_wire::msg::submap::MAX_CHUNK_CELL_BYTES;
use meshslam_wire::{
    Envelope, LaserScan, NodeId, RobotId, SubmapChunk, decode, encode, reassemble, samples, split,
};

const STAMP_NS: u64 = 1_765_650_000_123_456_789;

fn scan(c: &mut Criterion) {
    let env = Envelope::new(
        NodeId::Robot(RobotId(3)),
        1000,
        STAMP_NS,
        samples::laser_scan_181(),
    );
    let bytes = encode(&env).expect("sample encodes");
    let mut g = c.benchmark_group("scan_181");
    g.throughput(Throughput::Bytes(bytes.len() as u64));
    g.bench_function("encode", |b| b.iter(|| encode(black_box(&env))));
    g.bench_function("decode", |b| {
        b.iter(|| decode::<LaserScan>(black_box(&bytes)))
    });
    g.finish();
}

fn submap(c: &mut Criterion) {
    let submap = samples::submap_10k();
    let mut chunks = split(&submap, MAX_CHUNK_CELL_BYTES).expect("sample encodes");
    let chunk = chunks.remove(0);
    let env = Envelope::new(NodeId::Robot(RobotId(3)), 17, STAMP_NS, chunk.clone());
    let bytes = encode(&env).expect("sample encodes");
    let mut g = c.benchmark_group("submap_10k_chunk");
    g.throughput(Throughput::Bytes(bytes.len() as u64));
    g.bench_function("encode", |b| b.iter(|| encode(black_box(&env))));
    g.bench_function("decode", |b| {
        b.iter(|| decode::<SubmapChunk>(black_box(&bytes)))
    });
    g.finish();

    let mut g = c.benchmark_group("submap_10k");
    g.throughput(Throughput::Elements(10_000));
    g.bench_function("split_deflate_sha256", |b| {
        b.iter(|| split(black_box(&submap), MAX_CHUNK_CELL_BYTES))
    });
    let whole = vec![chunk];
    g.bench_function("reassemble_inflate_sha256", |b| {
        b.iter(|| reassemble(black_box(&whole)))
    });
    g.finish();
}

criterion_group!(benches, scan, submap);
criterion_main!(benches);
