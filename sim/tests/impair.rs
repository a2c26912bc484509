//! Link impairment backends against real sockets: the userspace forwarder on loopback;
//! the kernel backends in network namespaces the tests create (SKIPPED with the probe's
//! reason where the host cannot).

use std::collections::BTreeMap;
use std::net::SocketAddr;
use std::time::{Duration, Instant};

use meshslam_sim::impair::{
    BackendKind, CutMode, Forwarder, ForwarderConfig, HostProbe, Impairment, LinkImpairment,
    NetemBackend, Netns, NftTbfBackend, NodeInterface, PairNode, PairwiseBackend, Target,
    Transport, probe, radio_table_name,
};
use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::{TcpListener, TcpStream, UdpSocket};
use tokio::time::timeout;

const LIMIT: Duration = Duration::from_secs(10);

/// A TCP echo server on loopback.
async fn echo_server() -> SocketAddr {
    let l = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let addr = l.local_addr().unwrap();
    tokio::spawn(async move {
        loop {
            let Ok((mut s, _)) = l.accept().await else {
                return;
            };
            tokio::spawn(async move {
                let mut buf = vec![0u8; 64 * 1024];
                loop {
                    match s.read(&mut buf).await {
                        Ok(0) | Err(_) => return,
                        Ok(n) => {
                            if s.write_all(&buf[..n]).await.is_err() {
                                return;
                            }
                        }
                    }
                }
            });
        }
    });
    addr
}

async fn proxy(fwd: &Forwarder, transport: Transport, upstream: SocketAddr) -> SocketAddr {
    fwd.add_link("robot-1", "relay-1", transport, upstream)
        .await
        .unwrap()
        .listen_addr
}

fn link() -> Target {
    Target::link("relay-1", "robot-1")
}

async fn round_trip(s: &mut TcpStream, msg: &[u8]) -> Duration {
    let t0 = Instant::now();
    s.write_all(msg).await.unwrap();
    let mut back = vec![0u8; msg.len()];
    timeout(LIMIT, s.read_exact(&mut back))
        .await
        .unwrap()
        .unwrap();
    assert_eq!(back, msg);
    t0.elapsed()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn forwarder_delays_tcp() {
    let fwd = Forwarder::new(ForwarderConfig::default());
    let addr = proxy(&fwd, Transport::Tcp, echo_server().await).await;
    let mut s = TcpStream::connect(addr).await.unwrap();
    s.set_nodelay(true).unwrap();
    let base = round_trip(&mut s, b"hello").await;
    assert!(base < Duration::from_millis(150), "baseline rtt {base:?}");
    let delay = LinkImpairment {
        delay_ms: 150.0,
        ..LinkImpairment::NONE
    };
    fwd.apply(&link(), &delay).unwrap();
    // The delay applies each way: at least 300 ms round trip.
    let rtt = round_trip(&mut s, b"delayed").await;
    assert!(rtt >= Duration::from_millis(295), "rtt {rtt:?}");
    assert!(rtt < Duration::from_secs(3), "rtt {rtt:?}");
    let st = fwd.stats("robot-1", "relay-1").unwrap();
    assert_eq!(st.connections, 1);
    assert_eq!(st.forward_bytes, 12);
    assert_eq!(st.reverse_bytes, 12);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn forwarder_rate_limits_tcp() {
    let fwd = Forwarder::new(ForwarderConfig::default());
    // A sink that reports when it has everything.
    let sink = TcpListener::bind("127.0.0.1:0").await.unwrap();
    let upstream = sink.local_addr().unwrap();
    let total = 100_000usize;
    let received = tokio::spawn(async move {
        let (mut s, _) = sink.accept().await.unwrap();
        let mut got = 0;
        let mut buf = vec![0u8; 16 * 1024];
        while got < total {
            let n = s.read(&mut buf).await.unwrap();
            assert!(n > 0, "closed early at {got}");
            got += n;
        }
        Instant::now()
    });
    let addr = proxy(&fwd, Transport::Tcp, upstream).await;
    // 1600 kbit/s = 200 kB/s: 100 kB takes about 0.5 s (less the 3 kB burst).
    fwd.apply(
        &link(),
        &LinkImpairment {
            rate_kbps: Some(1600.0),
            ..LinkImpairment::NONE
        },
    )
    .unwrap();
    let mut s = TcpStream::connect(addr).await.unwrap();
    let t0 = Instant::now();
    s.write_all(&vec![7u8; total]).await.unwrap();
    let done = timeout(LIMIT, received).await.unwrap().unwrap();
    let took = done - t0;
    assert!(
        took >= Duration::from_millis(420),
        "100 kB at 200 kB/s took {took:?}"
    );
    assert!(took < Duration::from_secs(3), "took {took:?}");
    assert_eq!(
        fwd.stats("robot-1", "relay-1").unwrap().forward_bytes,
        total as u64
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn forwarder_freezes_tcp_on_cut_and_resumes_on_heal() {
    let fwd = Forwarder::new(ForwarderConfig::default());
    let addr = proxy(&fwd, Transport::Tcp, echo_server().await).await;
    let mut s = TcpStream::connect(addr).await.unwrap();
    round_trip(&mut s, b"before").await;
    let cut = LinkImpairment {
        cut: true,
        ..LinkImpairment::NONE
    };
    fwd.apply(&Target::node("robot-1"), &cut).unwrap();
    s.write_all(b"during").await.unwrap();
    let mut back = [0u8; 6];
    // Nothing may come back while cut (checked over a 400 ms window).
    let r = timeout(Duration::from_millis(400), s.read_exact(&mut back)).await;
    assert!(r.is_err(), "data crossed a cut link");
    fwd.apply(&link(), &LinkImpairment::NONE).unwrap();
    timeout(LIMIT, s.read_exact(&mut back))
        .await
        .unwrap()
        .unwrap();
    assert_eq!(&back, b"during");
    assert_eq!(fwd.stats("robot-1", "relay-1").unwrap().closed_by_cut, 0);
}

/// A connection attempted across a frozen link fails at once (nothing reaches upstream),
/// so no stale handshake is replayed at heal; after the heal new connections work.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn forwarder_refuses_connections_while_cut() {
    let fwd = Forwarder::new(ForwarderConfig::default());
    let addr = proxy(&fwd, Transport::Tcp, echo_server().await).await;
    let cut = LinkImpairment {
        cut: true,
        ..LinkImpairment::NONE
    };
    fwd.apply(&link(), &cut).unwrap();
    let mut s = TcpStream::connect(addr).await.unwrap();
    let mut buf = [0u8; 4];
    // The forwarder closes it: EOF or a reset, within the limit.
    let r = timeout(LIMIT, async {
        let _ = s.write_all(b"ping").await;
        s.read(&mut buf).await
    })
    .await
    .expect("a connection made while cut is closed at once");
    assert!(
        matches!(r, Ok(0) | Err(_)),
        "data crossed a cut link: {r:?}"
    );
    let stats = fwd.stats("robot-1", "relay-1").unwrap();
    assert_eq!(stats.connections, 0, "{stats:?}");
    assert_eq!(stats.closed_by_cut, 1, "{stats:?}");
    fwd.apply(&link(), &LinkImpairment::NONE).unwrap();
    let mut s = TcpStream::connect(addr).await.unwrap();
    round_trip(&mut s, b"after").await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn forwarder_closes_tcp_on_cut_in_close_mode() {
    let fwd = Forwarder::new(ForwarderConfig {
        cut_mode: CutMode::Close,
        ..ForwarderConfig::default()
    });
    let addr = proxy(&fwd, Transport::Tcp, echo_server().await).await;
    let mut s = TcpStream::connect(addr).await.unwrap();
    round_trip(&mut s, b"x").await;
    let cut = LinkImpairment {
        cut: true,
        ..LinkImpairment::NONE
    };
    fwd.apply(&link(), &cut).unwrap();
    let mut buf = [0u8; 8];
    let n = timeout(LIMIT, s.read(&mut buf)).await.unwrap().unwrap_or(0);
    assert_eq!(n, 0, "the connection must be closed by the cut");
    // New connections are refused (closed at once) while cut.
    let mut s2 = TcpStream::connect(addr).await.unwrap();
    let n = timeout(LIMIT, s2.read(&mut buf))
        .await
        .unwrap()
        .unwrap_or(0);
    assert_eq!(n, 0);
    fwd.clear(&link()).unwrap();
    let mut s3 = TcpStream::connect(addr).await.unwrap();
    round_trip(&mut s3, b"healed").await;
    assert!(fwd.stats("robot-1", "relay-1").unwrap().closed_by_cut >= 2);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn forwarder_turns_tcp_loss_into_retransmission_delay() {
    let fwd = Forwarder::new(ForwarderConfig {
        tcp_rto_ms: 20.0,
        seed: 5,
        ..ForwarderConfig::default()
    });
    let addr = proxy(&fwd, Transport::Tcp, echo_server().await).await;
    let mut s = TcpStream::connect(addr).await.unwrap();
    s.set_nodelay(true).unwrap();
    fwd.apply(
        &link(),
        &LinkImpairment {
            loss: 0.3,
            ..LinkImpairment::NONE
        },
    )
    .unwrap();
    let mut slow = 0;
    for i in 0..60u32 {
        let msg = format!("message {i:04}");
        // round_trip checks every byte came back intact and in order.
        if round_trip(&mut s, msg.as_bytes()).await >= Duration::from_millis(19) {
            slow += 1;
        }
    }
    // P(a chunk needs a retransmission) = 0.3 each way: ~51 modelled retransmissions and
    // about half the round trips delayed by at least one 20 ms timeout.
    let st = fwd.stats("robot-1", "relay-1").unwrap();
    assert!(
        st.retransmissions >= 20,
        "retransmissions {}",
        st.retransmissions
    );
    assert!(slow >= 10, "only {slow}/60 round trips were delayed");
}

/// A UDP socket on loopback that counts what it receives (and echoes it back if `echo`).
async fn udp_server(echo: bool) -> (SocketAddr, tokio::sync::watch::Receiver<u64>) {
    let s = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let addr = s.local_addr().unwrap();
    let (tx, rx) = tokio::sync::watch::channel(0u64);
    tokio::spawn(async move {
        let mut buf = vec![0u8; 65_536];
        let mut count = 0;
        loop {
            let Ok((n, from)) = s.recv_from(&mut buf).await else {
                return;
            };
            count += 1;
            tx.send_replace(count);
            if echo {
                let _ = s.send_to(&buf[..n], from).await;
            }
        }
    });
    (addr, rx)
}

/// Waits until the counter stops moving (or reaches `want`), bounded.
async fn settle(rx: &tokio::sync::watch::Receiver<u64>, want: u64) -> u64 {
    let deadline = Instant::now() + LIMIT;
    let mut last = u64::MAX;
    loop {
        let now = *rx.borrow();
        if now >= want || (now == last && now > 0) || Instant::now() > deadline {
            return now;
        }
        last = now;
        tokio::time::sleep(Duration::from_millis(150)).await;
    }
}

/// Polls the link's counters until `done` holds (bounded).
async fn stats_when(
    fwd: &Forwarder,
    done: impl Fn(&meshslam_sim::impair::LinkStats) -> bool,
) -> meshslam_sim::impair::LinkStats {
    let deadline = Instant::now() + LIMIT;
    loop {
        let st = fwd.stats("robot-1", "relay-1").unwrap();
        if done(&st) {
            return st;
        }
        assert!(
            Instant::now() < deadline,
            "counters never got there: {st:?}"
        );
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn forwarder_drops_udp_at_the_loss_ratio_and_on_cut() {
    let fwd = Forwarder::new(ForwarderConfig {
        seed: 11,
        ..ForwarderConfig::default()
    });
    let (upstream, count) = udp_server(false).await;
    let addr = proxy(&fwd, Transport::Udp, upstream).await;
    let client = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    client.connect(addr).await.unwrap();
    fwd.apply(
        &link(),
        &LinkImpairment {
            loss: 0.3,
            ..LinkImpairment::NONE
        },
    )
    .unwrap();
    let sent = 1000u64;
    for i in 0..sent {
        client.send(&i.to_le_bytes()).await.unwrap();
        if i % 20 == 0 {
            tokio::time::sleep(Duration::from_millis(1)).await;
        }
    }
    let st = stats_when(&fwd, |st| {
        st.datagrams_forwarded + st.dropped_loss + st.dropped_queue == sent
    })
    .await;
    let ratio = st.dropped_loss as f64 / sent as f64;
    assert!((0.24..=0.36).contains(&ratio), "drop ratio {ratio}");
    assert_eq!(st.dropped_queue, 0);
    let got = settle(&count, st.datagrams_forwarded).await;
    assert_eq!(
        got, st.datagrams_forwarded,
        "every datagram not drawn lost arrives"
    );
    // Cut: nothing arrives, every datagram is counted as dropped by the cut.
    fwd.apply(
        &link(),
        &LinkImpairment {
            cut: true,
            ..LinkImpairment::NONE
        },
    )
    .unwrap();
    for i in 0..50u64 {
        client.send(&i.to_le_bytes()).await.unwrap();
    }
    stats_when(&fwd, |st| st.dropped_cut == 50).await;
    // Heal, send one more: it is the only one to arrive after the cut.
    let before = *count.borrow();
    fwd.clear(&link()).unwrap();
    client.send(b"after").await.unwrap();
    let after = settle(&count, before + 1).await;
    assert_eq!(after, before + 1);
    assert_eq!(fwd.stats("robot-1", "relay-1").unwrap().dropped_cut, 50);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn forwarder_delays_and_rate_limits_udp_both_ways() {
    let fwd = Forwarder::new(ForwarderConfig::default());
    let (upstream, _count) = udp_server(true).await;
    let addr = proxy(&fwd, Transport::Udp, upstream).await;
    let client = UdpSocket::bind("127.0.0.1:0").await.unwrap();
    client.connect(addr).await.unwrap();
    fwd.apply(
        &link(),
        &LinkImpairment {
            delay_ms: 100.0,
            ..LinkImpairment::NONE
        },
    )
    .unwrap();
    let mut buf = vec![0u8; 2048];
    let t0 = Instant::now();
    client.send(b"ping").await.unwrap();
    let n = timeout(LIMIT, client.recv(&mut buf))
        .await
        .unwrap()
        .unwrap();
    let rtt = t0.elapsed();
    assert_eq!(&buf[..n], b"ping");
    assert!(rtt >= Duration::from_millis(195), "udp rtt {rtt:?}");
    // 800 kbit/s = 100 kB/s each way: 50 x 1000 B echoed takes >= ~0.45 s.
    fwd.apply(
        &link(),
        &LinkImpairment {
            rate_kbps: Some(800.0),
            ..LinkImpairment::NONE
        },
    )
    .unwrap();
    let t0 = Instant::now();
    for _ in 0..50 {
        client.send(&[1u8; 1000]).await.unwrap();
    }
    for _ in 0..50 {
        timeout(LIMIT, client.recv(&mut buf))
            .await
            .unwrap()
            .unwrap();
    }
    let took = t0.elapsed();
    assert!(
        took >= Duration::from_millis(400),
        "50 kB at 100 kB/s took {took:?}"
    );
    assert!(took < Duration::from_secs(4), "took {took:?}");
}

/// The probe when the kernel backend `kind` can run here; otherwise prints SKIPPED with
/// the probe's reason. With CI=true on a root host with `tc`, only a kernel without the
/// qdisc module may skip; anything else the probe finds wrong fails the test.
fn kernel_host(test: &str, kind: BackendKind) -> Option<HostProbe> {
    let p = probe();
    match p.supports(kind) {
        Ok(()) => Some(p),
        Err(reason) => {
            let strict = std::env::var("CI").is_ok_and(|v| v == "true")
                && p.net_admin.is_available()
                && p.tc.is_available();
            let kernel_lacks_qdisc = reason.contains("qdisc kind is unknown");
            if strict && !kernel_lacks_qdisc {
                panic!("{test}: CI host is root with tc but {kind:?} does not work: {reason}\n{p}");
            }
            eprintln!("SKIPPED {test}: {kind:?} unavailable: {reason}");
            None
        }
    }
}

/// Two namespaces joined by a veth pair: `va` 10.77.0.1 in `a`, `vb` 10.77.0.2 in `b`,
/// with a packet counter on UDP port 9999 in `b`.
struct Pair {
    a: Netns,
    b: Netns,
}

impl Pair {
    fn new(tag: &str) -> Pair {
        let pid = std::process::id();
        let a = Netns::create(format!("msl-{tag}-a-{pid}")).unwrap();
        let b = Netns::create(format!("msl-{tag}-b-{pid}")).unwrap();
        a.run(
            "ip",
            &[
                "link",
                "add",
                "va",
                "type",
                "veth",
                "peer",
                "name",
                "vb",
                "netns",
                b.name(),
            ],
        )
        .unwrap();
        a.run("ip", &["addr", "add", "10.77.0.1/24", "dev", "va"])
            .unwrap();
        b.run("ip", &["addr", "add", "10.77.0.2/24", "dev", "vb"])
            .unwrap();
        a.run("ip", &["link", "set", "va", "up"]).unwrap();
        b.run("ip", &["link", "set", "vb", "up"]).unwrap();
        meshslam_sim::impair::run_in(
            Some(b.name()),
            "nft",
            &["-f", "-"],
            Some("table inet cnt {\n chain in {\n  type filter hook input priority 0;\n  udp dport 9999 counter\n }\n}\n"),
        )
        .unwrap();
        let pair = Pair { a, b };
        // Resolve the neighbour first so no datagram waits on ARP.
        let deadline = Instant::now() + LIMIT;
        while pair.received() < 3 {
            assert!(
                Instant::now() < deadline,
                "veth pair does not carry traffic"
            );
            pair.send(1, 10);
        }
        pair
    }

    fn interfaces(&self) -> BTreeMap<String, NodeInterface> {
        BTreeMap::from([(
            "robot-1".to_owned(),
            NodeInterface {
                netns: Some(self.a.name().to_owned()),
                dev: "va".to_owned(),
            },
        )])
    }

    /// Sends `n` UDP datagrams of `size` bytes from `a` to `b`.
    fn send(&self, n: u32, size: u32) {
        let script = format!(
            "for i in $(seq 1 {n}); do printf '%{size}s' x > /dev/udp/10.77.0.2/9999 2>/dev/null; done; true"
        );
        // (A datagram dropped by nft on output fails the send with EPERM: ignored.)
        self.a.run("bash", &["-c", &script]).unwrap();
    }

    /// Datagrams counted in `b` once the count is steady.
    fn received(&self) -> u64 {
        let read = || {
            let out = self
                .b
                .run("nft", &["list", "table", "inet", "cnt"])
                .unwrap();
            out.split("packets ")
                .nth(1)
                .and_then(|s| s.split_whitespace().next())
                .and_then(|s| s.parse::<u64>().ok())
                .unwrap()
        };
        let mut last = read();
        for _ in 0..50 {
            std::thread::sleep(Duration::from_millis(30));
            let now = read();
            if now == last {
                return now;
            }
            last = now;
        }
        last
    }

    /// Datagrams that got through out of `n` sent.
    fn through(&self, n: u32, size: u32) -> u64 {
        let before = self.received();
        self.send(n, size);
        self.received() - before
    }
}

/// Loss, cut and heal measured through the veth pair.
fn check_loss_and_cut(pair: &Pair, backend: &dyn Impairment, base: LinkImpairment) {
    let node = Target::node("robot-1");
    backend
        .apply(&node, &LinkImpairment { loss: 0.3, ..base })
        .unwrap();
    let got = pair.through(400, 10);
    assert!(
        (220..=340).contains(&got),
        "30 % loss let {got}/400 through"
    );
    backend
        .apply(&node, &LinkImpairment { cut: true, ..base })
        .unwrap();
    assert_eq!(pair.through(100, 10), 0, "a cut node sent traffic");
    backend.apply(&node, &base).unwrap();
    assert!(pair.through(100, 10) >= 98, "healed link loses traffic");
    backend.clear(&node).unwrap();
    assert!(pair.through(100, 10) >= 98);
}

#[test]
fn nft_tbf_backend_drops_cuts_and_limits_in_a_netns() {
    let test = "nft_tbf_backend_drops_cuts_and_limits_in_a_netns";
    if kernel_host(test, BackendKind::NftTbf).is_none() {
        return;
    }
    let pair = Pair::new("nft");
    let backend = NftTbfBackend::new(pair.interfaces());
    check_loss_and_cut(&pair, &backend, LinkImpairment::NONE);
    // Delay is not this backend's: refused, not ignored.
    let delayed = LinkImpairment {
        delay_ms: 10.0,
        ..LinkImpairment::NONE
    };
    assert!(backend.apply(&Target::node("robot-1"), &delayed).is_err());
    assert!(
        backend
            .apply(&Target::link("robot-1", "relay-1"), &LinkImpairment::NONE)
            .is_err()
    );
    // tbf at 64 kbit/s: a burst of 300 x 1000 B mostly does not get through.
    let unlimited = pair.through(300, 1000);
    assert!(unlimited >= 290, "unlimited: {unlimited}/300");
    backend
        .apply(
            &Target::node("robot-1"),
            &LinkImpairment {
                rate_kbps: Some(64.0),
                ..LinkImpairment::NONE
            },
        )
        .unwrap();
    let qdisc = pair.a.run("tc", &["qdisc", "show", "dev", "va"]).unwrap();
    assert!(qdisc.contains("tbf") && qdisc.contains("64Kbit"), "{qdisc}");
    let limited = pair.through(300, 1000);
    assert!(
        limited < 100,
        "64 kbit/s let {limited}/300 x 1000 B through"
    );
    backend.clear(&Target::node("robot-1")).unwrap();
    assert!(pair.through(300, 1000) >= 290);
}

#[test]
fn netem_backend_drops_cuts_and_delays_in_a_netns() {
    let test = "netem_backend_drops_cuts_and_delays_in_a_netns";
    if kernel_host(test, BackendKind::Netem).is_none() {
        return;
    }
    let pair = Pair::new("netem");
    let backend = NetemBackend::new(pair.interfaces());
    let base = LinkImpairment {
        delay_ms: 20.0,
        ..LinkImpairment::NONE
    };
    check_loss_and_cut(&pair, &backend, base);
    backend.apply(&Target::node("robot-1"), &base).unwrap();
    let qdisc = pair.a.run("tc", &["qdisc", "show", "dev", "va"]).unwrap();
    assert!(
        qdisc.contains("netem") && qdisc.contains("delay 20"),
        "{qdisc}"
    );
}

#[test]
fn probe_reports_every_capability_with_reasons() {
    let p = probe();
    println!("{p}");
    assert!(p.supports(BackendKind::Userspace).is_ok());
    for kind in [BackendKind::Netem, BackendKind::NftTbf] {
        if let Err(reason) = p.supports(kind) {
            assert!(!reason.is_empty());
        }
    }
    assert_eq!(
        p.best_kernel_backend().is_some(),
        p.supports(BackendKind::Netem).is_ok() || p.supports(BackendKind::NftTbf).is_ok()
    );
}

/// Three namespaces on one bridge (in a fourth): `robot-1` 10.78.0.1, `robot-2` 10.78.0.2,
/// `relay-1` 10.78.0.3, each on its `m0`, each counting UDP port 9999 by source.
struct Star {
    _hub: Netns,
    nodes: Vec<(String, Netns, String)>,
}

impl Star {
    const NAMES: [&'static str; 3] = ["robot-1", "robot-2", "relay-1"];

    fn new(tag: &str) -> Star {
        let pid = std::process::id();
        let hub = Netns::create(format!("msl-{tag}-hub-{pid}")).unwrap();
        hub.run("ip", &["link", "add", "br0", "type", "bridge"])
            .unwrap();
        hub.run("ip", &["link", "set", "br0", "up"]).unwrap();
        let mut nodes = Vec::new();
        for (i, name) in Self::NAMES.iter().enumerate() {
            let ns = Netns::create(format!("msl-{tag}-{i}-{pid}")).unwrap();
            let ip = format!("10.78.0.{}", i + 1);
            let hub_end = format!("h{i}");
            hub.run(
                "ip",
                &[
                    "link",
                    "add",
                    &hub_end,
                    "type",
                    "veth",
                    "peer",
                    "name",
                    "m0",
                    "netns",
                    ns.name(),
                ],
            )
            .unwrap();
            hub.run("ip", &["link", "set", &hub_end, "master", "br0", "up"])
                .unwrap();
            ns.run("ip", &["addr", "add", &format!("{ip}/24"), "dev", "m0"])
                .unwrap();
            ns.run("ip", &["link", "set", "m0", "up"]).unwrap();
            let rules: String = (1..=3)
                .filter(|j| *j != i + 1)
                .map(|j| format!("  ip saddr 10.78.0.{j} udp dport 9999 counter\n"))
                .collect();
            meshslam_sim::impair::run_in(
                Some(ns.name()),
                "nft",
                &["-f", "-"],
                Some(&format!(
                    "table inet cnt {{\n chain in {{\n  type filter hook input priority 0;\n{rules} }}\n}}\n"
                )),
            )
            .unwrap();
            nodes.push(((*name).to_owned(), ns, ip));
        }
        let star = Star { _hub: hub, nodes };
        // Every pair resolves its neighbour first (ARP) so no datagram waits on it.
        for from in 0..3 {
            for to in 0..3 {
                if from != to {
                    let deadline = Instant::now() + LIMIT;
                    while star.received(to, from) < 2 {
                        assert!(
                            Instant::now() < deadline,
                            "the bridge does not carry {from} -> {to}"
                        );
                        star.send(from, to, 1, 10);
                    }
                }
            }
        }
        star
    }

    fn backend(&self, kind: BackendKind) -> PairwiseBackend {
        let nodes = self
            .nodes
            .iter()
            .map(|(name, ns, ip)| {
                (
                    name.clone(),
                    PairNode {
                        iface: NodeInterface {
                            netns: Some(ns.name().to_owned()),
                            dev: "m0".to_owned(),
                        },
                        ip: ip.parse().unwrap(),
                    },
                )
            })
            .collect();
        PairwiseBackend::new(kind, nodes).unwrap()
    }

    fn send(&self, from: usize, to: usize, n: u32, size: u32) {
        let ip = &self.nodes[to].2;
        let script = format!(
            "for i in $(seq 1 {n}); do printf '%{size}s' x > /dev/udp/{ip}/9999 2>/dev/null; done; true"
        );
        self.nodes[from].1.run("bash", &["-c", &script]).unwrap();
    }

    /// Datagrams `to` counted from `from` (now).
    fn count(&self, to: usize, from: usize) -> u64 {
        let out = self.nodes[to]
            .1
            .run("nft", &["list", "table", "inet", "cnt"])
            .unwrap();
        let src = format!("ip saddr {} ", self.nodes[from].2);
        out.lines()
            .find(|l| l.contains(&src))
            .and_then(|l| l.split("packets ").nth(1))
            .and_then(|s| s.split_whitespace().next())
            .and_then(|s| s.parse().ok())
            .unwrap()
    }

    /// Datagrams `to` counted from `from` once the count is steady.
    fn received(&self, to: usize, from: usize) -> u64 {
        let mut last = self.count(to, from);
        for _ in 0..50 {
            std::thread::sleep(Duration::from_millis(30));
            let now = self.count(to, from);
            if now == last {
                return now;
            }
            last = now;
        }
        last
    }

    fn through(&self, from: usize, to: usize, n: u32, size: u32) -> u64 {
        let before = self.received(to, from);
        self.send(from, to, n, size);
        self.received(to, from) - before
    }
}

fn table(links: &[(&str, &str, LinkImpairment)]) -> Vec<(String, String, LinkImpairment)> {
    links
        .iter()
        .map(|(a, b, imp)| ((*a).to_owned(), (*b).to_owned(), *imp))
        .collect()
}

/// A cut between robots, loss between robot 1 and the relay, a rate limit between robot 2
/// and the relay, all at once on one bridge; then healed and removed.
fn check_pairwise(kind: BackendKind, tag: &str) {
    let star = Star::new(tag);
    let backend = star.backend(kind);
    let cut = LinkImpairment {
        cut: true,
        ..LinkImpairment::NONE
    };
    let lossy = LinkImpairment {
        loss: 0.3,
        ..LinkImpairment::NONE
    };
    let slow = LinkImpairment {
        rate_kbps: Some(64.0),
        ..LinkImpairment::NONE
    };
    let links = table(&[
        ("robot-1", "robot-2", cut),
        ("robot-1", "relay-1", lossy),
        ("robot-2", "relay-1", slow),
    ]);
    let out = backend.apply_table(&links);
    assert!(out.failed.is_empty(), "{:?}", out.failed);
    assert_eq!(out.changed.len(), 3);
    // The same table again changes nothing in the kernel.
    assert!(backend.apply_table(&links).changed.is_empty());

    assert_eq!(
        star.through(0, 1, 100, 10),
        0,
        "robot 1 -> robot 2 through a cut"
    );
    assert_eq!(
        star.through(1, 0, 100, 10),
        0,
        "robot 2 -> robot 1 through a cut"
    );
    let got = star.through(0, 2, 400, 10);
    assert!(
        (220..=340).contains(&got),
        "30 % loss let {got}/400 through"
    );
    // HTB queues what is over the rate: in one second at 64 kbit/s about 8 kB of 300 kB.
    let before = star.received(2, 1);
    star.send(1, 2, 300, 1000);
    std::thread::sleep(Duration::from_secs(1));
    let in_1s = star.count(2, 1) - before;
    assert!(
        in_1s < 100,
        "64 kbit/s let {in_1s}/300 x 1000 B through in 1 s"
    );
    // The relay's other peers are not limited by robot 2's class.
    assert!(
        star.through(2, 0, 100, 10) >= 60,
        "relay -> robot 1 (30 % loss only)"
    );

    let healed = table(&[
        ("robot-1", "robot-2", LinkImpairment::NONE),
        ("robot-1", "relay-1", LinkImpairment::NONE),
        ("robot-2", "relay-1", LinkImpairment::NONE),
    ]);
    let out = backend.apply_table(&healed);
    assert!(out.failed.is_empty(), "{:?}", out.failed);
    for (from, to) in [(0, 1), (1, 0), (0, 2)] {
        let got = star.through(from, to, 100, 10);
        assert!(got >= 98, "{from} -> {to} after the heal: {got}/100");
    }
    // What queued behind the 64 kbit/s limit may still drain at that rate after the heal
    // (in some runs it did, in others it was gone), so the rate-limited pair is checked
    // on fresh qdiscs: everything removed, the healed table applied again.
    backend.clear_all().unwrap();
    let out = backend.apply_table(&healed);
    assert!(out.failed.is_empty() && out.changed.len() == 3, "{out:?}");
    let burst = star.through(1, 2, 300, 1000);
    assert!(
        burst >= 290,
        "healed robot 2 -> relay: {burst}/300 x 1000 B got through"
    );
    // A per-link apply through the trait touches only that pair.
    backend
        .apply(&Target::link("robot-2", "relay-1"), &cut)
        .unwrap();
    assert_eq!(star.through(1, 2, 50, 10), 0);
    assert!(star.through(0, 2, 50, 10) >= 49);
    backend.clear(&Target::link("robot-2", "relay-1")).unwrap();
    assert!(star.through(1, 2, 50, 10) >= 49);

    backend.clear_all().unwrap();
    for (_, ns, _) in &star.nodes {
        assert!(
            ns.run("nft", &["list", "table", "inet", &radio_table_name("m0")])
                .is_err(),
            "radio table left behind"
        );
        let qdisc = ns.run("tc", &["qdisc", "show", "dev", "m0"]).unwrap();
        assert!(!qdisc.contains("htb"), "{qdisc}");
    }
}

#[test]
fn pairwise_nft_backend_impairs_each_peer_on_its_own() {
    let test = "pairwise_nft_backend_impairs_each_peer_on_its_own";
    if kernel_per_pair(test, BackendKind::NftTbf) {
        check_pairwise(BackendKind::NftTbf, "pnft");
    }
}

#[test]
fn pairwise_netem_backend_impairs_each_peer_on_its_own() {
    let test = "pairwise_netem_backend_impairs_each_peer_on_its_own";
    if kernel_per_pair(test, BackendKind::Netem) {
        check_pairwise(BackendKind::Netem, "pnem");
    }
}

/// Whether the per-pair backend `kind` runs here (as [`kernel_host`], plus HTB).
fn kernel_per_pair(test: &str, kind: BackendKind) -> bool {
    let Some(p) = kernel_host(test, kind) else {
        return false;
    };
    match p.supports_per_pair(kind) {
        Ok(()) => true,
        Err(reason) => {
            if std::env::var("CI").is_ok_and(|v| v == "true")
                && !reason.contains("qdisc kind is unknown")
            {
                panic!("{test}: CI host runs {kind:?} but not per pair: {reason}\n{p}");
            }
            eprintln!("SKIPPED {test}: {reason}");
            false
        }
    }
}
