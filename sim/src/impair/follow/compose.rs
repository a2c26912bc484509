//! Where a compose service's container is on the mesh: its network namespace (linked into
//! /var/run/netns so `ip netns exec` reaches it), its mesh interface and address. Asks the
//! Docker CLI (`docker ps` by the compose labels, `docker inspect`), so it works with
//! `docker-compose` v1 and `docker compose` v2 alike.

use std::net::Ipv4Addr;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::Context;

use crate::impair::{NodeInterface, PairNode, run_in};

/// How long one `docker` call may take.
const DOCKER_TIMEOUT: Duration = Duration::from_secs(20);

/// Runs `docker args..`, returning stdout.
pub async fn docker(args: &[&str]) -> anyhow::Result<String> {
    let out = tokio::time::timeout(
        DOCKER_TIMEOUT,
        tokio::process::Command::new("docker")
            .args(args)
            .stdin(std::process::Stdio::null())
            .kill_on_drop(true)
            .output(),
    )
    .await
    .with_context(|| format!("`docker {}` took over {DOCKER_TIMEOUT:?}", args.join(" ")))?
    .with_context(|| {
        format!(
            "run `docker {}` (is the Docker CLI installed?)",
            args.join(" ")
        )
    })?;
    anyhow::ensure!(
        out.status.success(),
        "`docker {}` failed: {}",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr).trim()
    );
    Ok(String::from_utf8_lossy(&out.stdout).into_owned())
}

/// The running container of `service` in compose project `project`, if there is one.
pub async fn container_id(project: &str, service: &str) -> anyhow::Result<Option<String>> {
    let out = docker(&[
        "ps",
        "-q",
        "--no-trunc",
        "--filter",
        &format!("label=com.docker.compose.project={project}"),
        "--filter",
        &format!("label=com.docker.compose.service={service}"),
    ])
    .await?;
    Ok(out
        .lines()
        .next()
        .map(|l| l.trim().to_owned())
        .filter(|l| !l.is_empty()))
}

/// The host path of compose volume `volume` of `project` (for the simulator's link feed).
pub async fn volume_path(project: &str, volume: &str) -> anyhow::Result<PathBuf> {
    let name = format!("{project}_{volume}");
    let out = docker(&["volume", "inspect", "-f", "{{.Mountpoint}}", &name])
        .await
        .with_context(|| format!("find volume {name} (is the compose mission up?)"))?;
    Ok(PathBuf::from(out.trim()))
}

/// A container's process id and its address on the network whose name ends with
/// `_<network>` (compose prefixes network names with the project).
pub async fn pid_and_ip(id: &str, network: &str) -> anyhow::Result<(u32, Ipv4Addr)> {
    let out = docker(&[
        "inspect",
        "-f",
        "{{.State.Pid}}{{range $k, $v := .NetworkSettings.Networks}} {{$k}}={{$v.IPAddress}}{{end}}",
        id,
    ])
    .await?;
    let mut words = out.split_whitespace();
    let pid: u32 = words
        .next()
        .and_then(|p| p.parse().ok())
        .filter(|p| *p > 0)
        .with_context(|| format!("container {id} is not running: {}", out.trim()))?;
    let suffix = format!("_{network}");
    let ip = words
        .filter_map(|w| w.split_once('='))
        .find(|(net, _)| net.ends_with(&suffix) || *net == network)
        .map(|(_, ip)| ip)
        .with_context(|| {
            format!(
                "container {id} is not on a network named *{suffix}: {}",
                out.trim()
            )
        })?;
    let ip: Ipv4Addr = ip
        .parse()
        .with_context(|| format!("container {id}: address {ip:?} on {network}"))?;
    Ok((pid, ip))
}

/// Links `/proc/<pid>/ns/net` as `/var/run/netns/<name>` (replacing a stale link) and
/// finds the interface holding `ip` in it.
pub fn link_netns(name: &str, pid: u32, ip: Ipv4Addr) -> anyhow::Result<NodeInterface> {
    let dir = PathBuf::from("/var/run/netns");
    std::fs::create_dir_all(&dir).with_context(|| format!("create {}", dir.display()))?;
    let link = dir.join(name);
    match std::fs::remove_file(&link) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(e).with_context(|| format!("remove {}", link.display())),
    }
    std::os::unix::fs::symlink(format!("/proc/{pid}/ns/net"), &link)
        .with_context(|| format!("link {}", link.display()))?;
    let addrs = run_in(None, "ip", &["-n", name, "-o", "-4", "addr", "show"], None)?;
    let dev = addrs
        .lines()
        .find(|l| l.contains(&format!("inet {ip}/")))
        .and_then(|l| l.split_whitespace().nth(1))
        .map(|d| d.split('@').next().unwrap_or(d).to_owned())
        .with_context(|| format!("no interface with {ip} in namespace {name}: {addrs}"))?;
    Ok(NodeInterface {
        netns: Some(name.to_owned()),
        dev,
    })
}

/// Removes a namespace link made by [`link_netns`] (the namespace itself stays).
pub fn unlink_netns(name: &str) {
    let _ = std::fs::remove_file(PathBuf::from("/var/run/netns").join(name));
}

/// One managed compose service, resolved.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Resolved {
    pub container: String,
    pub pid: u32,
    pub node: PairNode,
}

/// Resolves `service` of `project` on `network`: `Ok(None)` while it has no running
/// container.
pub async fn resolve(
    project: &str,
    service: &str,
    network: &str,
    netns_name: &str,
) -> anyhow::Result<Option<Resolved>> {
    let Some(container) = container_id(project, service).await? else {
        return Ok(None);
    };
    let (pid, ip) = pid_and_ip(&container, network).await?;
    let iface = tokio::task::block_in_place(|| link_netns(netns_name, pid, ip))?;
    Ok(Some(Resolved {
        container,
        pid,
        node: PairNode { iface, ip },
    }))
}
