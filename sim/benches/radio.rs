//! Radio model cost per tick versus node count; userspace forwarder overhead.
//!
//!   cargo bench -p meshslam-sim --bench radio

#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::hint::black_box;
use std::net::SocketAddr;

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use meshslam_sim::impair::{Forwarder, ForwarderConfig, Transport};
use meshslam_sim::radio::{RadioConfig, RadioModel, Topology, WallSegments};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream};

/// A 60 m x 60 m site cut into 6 m rooms by walls (with door gaps): 200 wall segments.
fn rooms() -> WallSegments {
    let mut walls = Vec::new();
    for i in 0..=10 {
        let c = f64::from(i) * 6.0;
        for j in 0..10 {
            let (s, e) = (f64::from(j) * 6.0, f64::from(j) * 6.0 + 5.0);
            walls.push([[c, s], [c, e]]);
            walls.push([[s, c], [e, c]]);
        }
    }
    WallSegments::new(walls)
}

fn radio(c: &mut Criterion) {
    let env = rooms();
    let mut group = c.benchmark_group("radio_tick");
    for n in [10usize, 50, 100] {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let positions: Vec<[f64; 2]> = (0..n)
            .map(|_| [rng.random_range(0.0..60.0), rng.random_range(0.0..60.0)])
            .collect();
        let routers: Vec<bool> = (0..n).map(|i| i % 4 == 0).collect();
        let config = RadioConfig {
            shadow_sigma_db: 4.0,
            ..RadioConfig::default()
        };
        let mut model = RadioModel::new(config, 2).unwrap();
        group.throughput(Throughput::Elements((n * (n - 1) / 2) as u64));
        group.bench_with_input(BenchmarkId::new("links", n), &n, |b, _| {
            b.iter(|| black_box(model.tick(&env, &positions).unwrap().node_count()));
        });
        group.bench_with_input(BenchmarkId::new("links+topology", n), &n, |b, _| {
            b.iter(|| {
                let t = model.tick(&env, &positions).unwrap();
                black_box(Topology::new(t, &routers).unwrap().partitions().len())
            });
        });
    }
    group.finish();
}

async fn echo_server() -> SocketAddr {
    let l = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = l.local_addr().unwrap();
    tokio::spawn(async move {
        while let Ok((mut s, _)) = l.accept().await {
            tokio::spawn(async move {
                let _ = s.set_nodelay(true);
                let mut buf = vec![0u8; 64 * 1024];
                while let Ok(n) = s.read(&mut buf).await {
                    if n == 0 || s.write_all(&buf[..n]).await.is_err() {
                        return;
                    }
                }
            });
        }
    });
    addr
}

fn forwarder(c: &mut Criterion) {
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let fwd = rt.block_on(async { Forwarder::new(ForwarderConfig::default()) });
    let upstream = rt.block_on(echo_server());
    let proxied = rt.block_on(async {
        fwd.add_link("a", "b", Transport::Tcp, upstream)
            .await
            .unwrap()
            .listen_addr
    });
    let mut group = c.benchmark_group("forwarder");
    for (name, addr) in [("direct", upstream), ("proxied", proxied)] {
        let mut s = rt.block_on(TcpStream::connect(addr)).unwrap();
        s.set_nodelay(true).unwrap();
        let mut buf = vec![0u8; 64];
        group.throughput(Throughput::Elements(1));
        group.bench_function(BenchmarkId::new("rtt_64B", name), |b| {
            b.iter(|| {
                rt.block_on(async {
                    s.write_all(&[1u8; 64]).await.unwrap();
                    s.read_exact(&mut buf).await.unwrap();
                })
            });
        });
        let block = vec![2u8; 1 << 20];
        let mut back = vec![0u8; 1 << 20];
        group.throughput(Throughput::Bytes(block.len() as u64));
        group.bench_function(BenchmarkId::new("echo_1MiB", name), |b| {
            b.iter(|| {
                rt.block_on(async {
                    let (mut r, mut w) = s.split();
                    let send = w.write_all(&block);
                    let recv = r.read_exact(&mut back);
                    let (a, b) = tokio::join!(send, recv);
                    a.unwrap();
                    b.unwrap();
                })
            });
        });
    }
    group.finish();
}

criterion_group!(benches, radio, forwarder);
criterion_main!(benches);
