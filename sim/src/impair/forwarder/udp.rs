//! UDP proxying: one upstream socket per client address (a small NAT), datagrams shaped
//! and dropped per direction.

use std::collections::HashMap;
use std::net::SocketAddr;
use std::sync::Arc;
use std::time::Duration;

use tokio::net::UdpSocket;
use tokio::sync::mpsc;
use tokio::task::JoinSet;
use tokio::time::Instant;

use super::shape::TokenBucket;
use super::{Dir, Shared, bump};

const MAX_DATAGRAM: usize = 65_535;

#[derive(Debug)]
struct Datagram {
    release: Instant,
    data: Vec<u8>,
}

/// Drops (and counts) or queues one datagram.
fn admit(shared: &Shared, queue: &mpsc::Sender<Datagram>, data: &[u8]) {
    let imp = *shared.params.borrow();
    let c = &shared.counters;
    if imp.cut || imp.rate_kbps == Some(0.0) {
        bump(&c.dropped_cut, 1);
        return;
    }
    if shared.draw_loss(imp.loss) {
        bump(&c.dropped_loss, 1);
        return;
    }
    let d = Datagram {
        release: Instant::now() + Duration::from_secs_f64(imp.delay_ms / 1000.0),
        data: data.to_vec(),
    };
    if queue.try_send(d).is_err() {
        bump(&c.dropped_queue, 1);
    }
}

/// Sends queued datagrams at their release time and the rate.
async fn sender(
    shared: Shared,
    mut queue: mpsc::Receiver<Datagram>,
    socket: Arc<UdpSocket>,
    to: Option<SocketAddr>,
    dir: Dir,
) {
    let mut bucket = TokenBucket::new();
    while let Some(d) = queue.recv().await {
        // (A timer, even an elapsed one, costs a ~1 ms tick: only sleep when needed.)
        if d.release > Instant::now() {
            tokio::time::sleep_until(d.release).await;
        }
        let rate = shared.params.borrow().rate_kbps.filter(|r| *r > 0.0);
        if let Some(rate) = rate {
            let wait = bucket.take(d.data.len(), rate, shared.config.burst_bytes(rate));
            if !wait.is_zero() {
                tokio::time::sleep(wait).await;
            }
        }
        let sent = match to {
            Some(addr) => socket.send_to(&d.data, addr).await,
            None => socket.send(&d.data).await,
        };
        match sent {
            Ok(_) => {
                shared.add_bytes(dir, d.data.len());
                bump(&shared.counters.datagrams_forwarded, 1);
            }
            Err(e) => tracing::trace!("forwarder: UDP send failed: {e}"),
        }
    }
}

/// Replies from upstream for one client.
async fn reverse(shared: Shared, back: Arc<UdpSocket>, front: Arc<UdpSocket>, client: SocketAddr) {
    let (tx, rx) = mpsc::channel(shared.config.udp_queue_datagrams.max(1));
    let send = sender(shared.clone(), rx, front, Some(client), Dir::Reverse);
    let recv = async {
        let mut buf = vec![0u8; MAX_DATAGRAM];
        loop {
            match back.recv(&mut buf).await {
                Ok(n) => admit(&shared, &tx, &buf[..n]),
                // ICMP port unreachable from upstream shows up here: keep the session.
                Err(e) => {
                    tracing::trace!("forwarder: UDP upstream recv: {e}");
                    tokio::time::sleep(Duration::from_millis(5)).await;
                }
            }
        }
    };
    tokio::join!(send, recv);
}

/// The link's front socket loop (runs until aborted).
pub(crate) async fn serve(front: UdpSocket, upstream: SocketAddr, shared: Shared) {
    let front = Arc::new(front);
    let mut sessions: HashMap<SocketAddr, mpsc::Sender<Datagram>> = HashMap::new();
    let mut tasks = JoinSet::new();
    let mut buf = vec![0u8; MAX_DATAGRAM];
    let mut warned_full = false;
    loop {
        let (n, client) = tokio::select! {
            r = front.recv_from(&mut buf) => match r {
                Ok(x) => x,
                Err(e) => {
                    tracing::trace!("forwarder: UDP recv: {e}");
                    continue;
                }
            },
            Some(_) = tasks.join_next(), if !tasks.is_empty() => continue,
        };
        if !sessions.contains_key(&client) {
            if sessions.len() >= shared.config.max_udp_sessions {
                if !warned_full {
                    tracing::warn!("forwarder: UDP session table full; dropping new clients");
                    warned_full = true;
                }
                bump(&shared.counters.dropped_queue, 1);
                continue;
            }
            let back = match UdpSocket::bind("127.0.0.1:0").await {
                Ok(s) => s,
                Err(e) => {
                    tracing::warn!("forwarder: cannot bind a UDP upstream socket: {e}");
                    continue;
                }
            };
            if let Err(e) = back.connect(upstream).await {
                tracing::warn!("forwarder: cannot connect UDP to {upstream}: {e}");
                continue;
            }
            let back = Arc::new(back);
            let (tx, rx) = mpsc::channel(shared.config.udp_queue_datagrams.max(1));
            tasks.spawn(sender(shared.clone(), rx, back.clone(), None, Dir::Forward));
            tasks.spawn(reverse(shared.clone(), back, front.clone(), client));
            sessions.insert(client, tx);
        }
        if let Some(queue) = sessions.get(&client) {
            admit(&shared, queue, &buf[..n]);
        }
    }
}
