//! TCP proxying: accept, dial upstream, pump both directions through the shaping.

use std::net::SocketAddr;
use std::time::Duration;

use tokio::io::{AsyncReadExt, AsyncWriteExt};
use tokio::net::tcp::{OwnedReadHalf, OwnedWriteHalf};
use tokio::net::{TcpListener, TcpSocket, TcpStream};
use tokio::sync::{mpsc, watch};
use tokio::task::JoinSet;
use tokio::time::Instant;

use super::shape::TokenBucket;
use super::{CutMode, Dir, LinkImpairment, Shared, bump};

/// A socket with the configured kernel buffers (set before listen / connect, so the
/// window is sized from the start and accepted connections inherit them).
fn socket(buffer_bytes: Option<u32>) -> std::io::Result<TcpSocket> {
    let socket = TcpSocket::new_v4()?;
    if let Some(bytes) = buffer_bytes {
        socket.set_recv_buffer_size(bytes)?;
        socket.set_send_buffer_size(bytes)?;
    }
    Ok(socket)
}

/// The proxy's listener on 127.0.0.1 (a free port).
pub(crate) fn listener(buffer_bytes: Option<u32>) -> std::io::Result<TcpListener> {
    let socket = socket(buffer_bytes)?;
    socket.bind(SocketAddr::from(([127, 0, 0, 1], 0)))?;
    socket.listen(1024)
}

/// Accept loop of one link (runs until aborted; its connections die with it).
pub(crate) async fn serve(listener: TcpListener, upstream: SocketAddr, shared: Shared) {
    let mut connections = JoinSet::new();
    loop {
        tokio::select! {
            accepted = listener.accept() => match accepted {
                // A cut link carries no handshake either: a connection attempt made while
                // it is cut fails at once (the client retries), instead of waiting frozen
                // and replaying a stale handshake next to the client's fresh one at heal.
                Ok((client, _)) if shared.params.borrow().cut => {
                    bump(&shared.counters.closed_by_cut, 1);
                    drop(client);
                }
                Ok((client, _)) => {
                    connections.spawn(connection(client, upstream, shared.clone()));
                }
                Err(e) => {
                    tracing::warn!("forwarder: accept failed: {e}");
                    tokio::time::sleep(Duration::from_millis(20)).await;
                }
            },
            Some(_) = connections.join_next(), if !connections.is_empty() => {}
        }
    }
}

/// Resolves when the link is cut while the cut mode is `Close`.
async fn cut_closes(shared: &Shared, mut params: watch::Receiver<LinkImpairment>) {
    if shared.config.cut_mode != CutMode::Close {
        return std::future::pending().await;
    }
    loop {
        if params.borrow_and_update().cut {
            return;
        }
        if params.changed().await.is_err() {
            return std::future::pending().await;
        }
    }
}

async fn connection(client: TcpStream, upstream: SocketAddr, shared: Shared) {
    bump(&shared.counters.connections, 1);
    let mut params = shared.params.clone();
    if params.borrow().cut && shared.config.cut_mode == CutMode::Close {
        bump(&shared.counters.closed_by_cut, 1);
        return;
    }
    // Frozen: the connection is accepted but goes nowhere until heal.
    shared.wait_flowing(&mut params).await;
    let dialled = match socket(shared.config.tcp_socket_buffer_bytes) {
        Ok(s) => s.connect(upstream).await,
        Err(e) => Err(e),
    };
    let server = match dialled {
        Ok(s) => s,
        Err(e) => {
            tracing::warn!("forwarder: cannot reach {upstream}: {e}");
            return;
        }
    };
    let _ = client.set_nodelay(true);
    let _ = server.set_nodelay(true);
    let (client_rx, client_tx) = client.into_split();
    let (server_rx, server_tx) = server.into_split();
    let pumps = async {
        tokio::join!(
            pump(client_rx, server_tx, shared.clone(), Dir::Forward),
            pump(server_rx, client_tx, shared.clone(), Dir::Reverse),
        )
    };
    tokio::select! {
        _ = pumps => {}
        () = cut_closes(&shared, shared.params.clone()) => {
            bump(&shared.counters.closed_by_cut, 1);
            tracing::debug!("forwarder: connection to {upstream} closed by a cut");
        }
    }
}

#[derive(Debug)]
struct Chunk {
    release: Instant,
    data: Vec<u8>,
}

/// One direction: read chunks, stamp their release time, write them at the rate.
async fn pump(mut from: OwnedReadHalf, mut to: OwnedWriteHalf, shared: Shared, dir: Dir) {
    let (tx, mut rx) = mpsc::channel::<Chunk>(shared.config.queue_chunks.max(1));
    let reader = {
        let shared = shared.clone();
        async move {
            let mut params = shared.params.clone();
            let mut last_release = Instant::now();
            let chunk_bytes = shared.config.chunk_bytes.max(1);
            loop {
                shared.wait_flowing(&mut params).await;
                let mut buf = vec![0u8; chunk_bytes];
                let n = match from.read(&mut buf).await {
                    Ok(0) | Err(_) => break,
                    Ok(n) => n,
                };
                buf.truncate(n);
                let imp = *params.borrow();
                let extra = shared.tcp_loss_delay(imp.loss, dir);
                let due = Instant::now() + Duration::from_secs_f64(imp.delay_ms / 1000.0) + extra;
                // Byte streams stay in order: a chunk never overtakes the one before.
                last_release = last_release.max(due);
                if tx
                    .send(Chunk {
                        release: last_release,
                        data: buf,
                    })
                    .await
                    .is_err()
                {
                    break;
                }
            }
        }
    };
    let writer = async move {
        let mut params = shared.params.clone();
        let mut bucket = TokenBucket::new();
        while let Some(chunk) = rx.recv().await {
            // (A timer, even an elapsed one, costs a ~1 ms tick: only sleep when needed.)
            if chunk.release > Instant::now() {
                tokio::time::sleep_until(chunk.release).await;
            }
            let imp = *params.borrow();
            let piece = match imp.rate_kbps {
                Some(r) => (shared.config.burst_bytes(r) as usize).max(1),
                None => chunk.data.len().max(1),
            };
            for part in chunk.data.chunks(piece) {
                shared.wait_flowing(&mut params).await;
                // (The watch guard must not live across an await.)
                let rate = params.borrow().rate_kbps.filter(|r| *r > 0.0);
                if let Some(rate) = rate {
                    let wait = bucket.take(part.len(), rate, shared.config.burst_bytes(rate));
                    if !wait.is_zero() {
                        tokio::time::sleep(wait).await;
                    }
                }
                if to.write_all(part).await.is_err() {
                    return;
                }
                shared.add_bytes(dir, part.len());
            }
        }
        let _ = to.shutdown().await;
    };
    tokio::join!(reader, writer);
}
