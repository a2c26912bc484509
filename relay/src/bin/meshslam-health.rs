//! `meshslam-health`: the containers' health probe (Docker `HEALTHCHECK`, compose
//! `healthcheck`). The images have no shell and no curl, so this tiny std-only program is
//! copied into each of them.
//!
//! ```text
//! meshslam-health tcp HOST:PORT            # healthy when something accepts a TCP link
//! meshslam-health http HOST:PORT [PATH]    # healthy when GET PATH (default /) answers 2xx
//! ```
//!
//! A node listens on its mesh endpoint only once its Zenoh session is open (after its config
//! loaded and its `connect` endpoints answered), so `tcp` on the listen port says "the node
//! is up on the mesh"; the console is healthy when its web server answers. Exit 0 healthy,
//! 1 unhealthy (reason on stderr), 2 usage. Every step has a 2 s timeout.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream, ToSocketAddrs};
use std::process::ExitCode;
use std::time::Duration;

const TIMEOUT: Duration = Duration::from_secs(2);
const USAGE: &str = "usage: meshslam-health tcp HOST:PORT | http HOST:PORT [PATH]";

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let result = match args.as_slice() {
        [kind, addr] if kind == "tcp" => connect(addr).map(|_| ()),
        [kind, addr] if kind == "http" => http_get(addr, "/"),
        [kind, addr, path] if kind == "http" && path.starts_with('/') => http_get(addr, path),
        _ => {
            eprintln!("{USAGE}");
            return ExitCode::from(2);
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(why) => {
            eprintln!("meshslam-health: unhealthy: {why}");
            ExitCode::from(1)
        }
    }
}

fn resolve(addr: &str) -> Result<SocketAddr, String> {
    addr.to_socket_addrs()
        .map_err(|e| format!("cannot resolve {addr}: {e}"))?
        .next()
        .ok_or_else(|| format!("{addr} resolves to nothing"))
}

fn connect(addr: &str) -> Result<TcpStream, String> {
    let sock = resolve(addr)?;
    let stream =
        TcpStream::connect_timeout(&sock, TIMEOUT).map_err(|e| format!("connect {addr}: {e}"))?;
    stream
        .set_read_timeout(Some(TIMEOUT))
        .and_then(|()| stream.set_write_timeout(Some(TIMEOUT)))
        .map_err(|e| format!("socket timeouts: {e}"))?;
    Ok(stream)
}

fn http_get(addr: &str, path: &str) -> Result<(), String> {
    let mut stream = connect(addr)?;
    let request = format!("GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n");
    stream
        .write_all(request.as_bytes())
        .map_err(|e| format!("send request: {e}"))?;
    // The status line is all we need: "HTTP/1.1 200 OK".
    let mut head = [0u8; 64];
    let mut len = 0;
    while len < 12 {
        let n = stream
            .read(&mut head[len..])
            .map_err(|e| format!("read response: {e}"))?;
        if n == 0 {
            break;
        }
        len += n;
    }
    let line = String::from_utf8_lossy(&head[..len]);
    let status = line.split_whitespace().nth(1).unwrap_or("");
    if status.starts_with('2') && status.len() == 3 {
        Ok(())
    } else {
        Err(format!(
            "GET {path} on {addr} answered {:?}",
            line.lines().next().unwrap_or("")
        ))
    }
}
