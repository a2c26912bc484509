//! The simulator's radio model drives the containers' mesh links: the `sim` container writes
//! its link table to its volume, `meshslam-sim impair-follow` (a real process on the host,
//! as an operator runs it) applies it per pair inside every container's namespace, and
//! what each namespace holds is checked against what the follower says it applied.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use meshslam_sim::impair::{NodeInterface, probe, radio_table_name};
use serde_json::Value;

use super::{Mission, docker_or_skip, run};
use crate::support::{Proc, tempdir};

/// The mesh nodes of the compose mission by the simulator's names, with their services.
const NODES: [(&str, &str); 6] = [
    ("robot-1", "agent-1"),
    ("robot-2", "agent-2"),
    ("robot-3", "agent-3"),
    ("relay-1", "relay-1"),
    ("relay-2", "relay-2"),
    ("console-0", "console"),
];

fn read_status(path: &std::path::Path) -> Option<Value> {
    serde_json::from_slice(&std::fs::read(path).ok()?).ok()
}

/// The follower's status once it manages every node, within `within`.
async fn wait_status(path: &std::path::Path, follower: &mut Proc, within: Duration) -> Value {
    let start = Instant::now();
    loop {
        if let Some(s) = read_status(path) {
            let all = NODES.iter().all(|(n, _)| s["nodes"].get(n).is_some());
            if all && s["tables"].as_u64().unwrap_or(0) >= 2 {
                return s;
            }
        }
        assert!(
            follower.is_running(),
            "impair-follow exited:\n{}",
            follower.log_text()
        );
        assert!(
            start.elapsed() < within,
            "impair-follow did not manage all six nodes within {within:?}: {:?}\n{}",
            read_status(path),
            follower.log_text()
        );
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
}

/// `nft list table` of the radio rules in `iface`'s namespace ("" when there is none).
async fn radio_rules(iface: &NodeInterface) -> String {
    let ns = iface.netns.as_deref().expect("a netns");
    run(
        "ip",
        &[
            "netns",
            "exec",
            ns,
            "nft",
            "list",
            "table",
            "inet",
            &radio_table_name(&iface.dev),
        ],
        &[],
        Duration::from_secs(10),
    )
    .await
    .unwrap_or_default()
}

/// Packets counted by the rule of `rules` that contains `needle`.
fn rule_packets(rules: &str, needle: &str) -> Option<u64> {
    rules
        .lines()
        .find(|l| l.contains(needle))
        .and_then(|l| l.split("packets ").nth(1))
        .and_then(|s| s.split_whitespace().next())
        .and_then(|s| s.parse().ok())
}

/// Checks every pair of a status against the rules the namespaces hold; `Err` names the
/// first mismatch.
fn check_rules(
    status: &Value,
    rules: &BTreeMap<&str, String>,
    kind: &str,
) -> Result<(usize, usize), String> {
    let ip = |n: &str| status["nodes"][n]["ip"].as_str().unwrap_or("?").to_owned();
    let (mut cut, mut lossy) = (0, 0);
    for p in status["pairs"].as_array().into_iter().flatten() {
        let (a, b) = (p["a"].as_str().unwrap_or(""), p["b"].as_str().unwrap_or(""));
        let is_cut = p["cut"].as_bool() == Some(true);
        let loss = p["loss"].as_f64().unwrap_or(0.0);
        for (from, to) in [(a, b), (b, a)] {
            let r = rules.get(from).ok_or(format!("no rules read for {from}"))?;
            let to_ip = ip(to);
            let drop = format!("ip daddr {to_ip} counter packets");
            let has_drop = r
                .lines()
                .any(|l| l.contains(&drop) && l.trim_end().ends_with("drop"));
            if has_drop != is_cut {
                return Err(format!(
                    "{from} -> {to} ({to_ip}): cut {is_cut} but drop rule {has_drop}:\n{r}"
                ));
            }
            if !r.contains(&format!("ip daddr {to_ip} meta priority set")) {
                return Err(format!("{from}: no class for {to} ({to_ip}):\n{r}"));
            }
            let n = (loss * 10_000.0).round() as u64;
            let has_loss = r.contains(&format!("ip daddr {to_ip} numgen random mod 10000 < {n} "));
            if kind == "NftTbf" && !is_cut && n > 0 && !has_loss {
                return Err(format!(
                    "{from} -> {to}: loss {loss} not in the rules:\n{r}"
                ));
            }
        }
        if is_cut {
            cut += 1;
        } else if loss > 0.0 {
            lossy += 1;
        }
    }
    Ok((cut, lossy))
}

/// The radio model's link table reaches the kernel of every container, pair by pair, and
/// follows it as the robots move; stopping the follower removes every rule.
pub(super) async fn compose_radio_model_drives_the_mesh_links() {
    let test = "compose_radio_model_drives_the_mesh_links";
    if !docker_or_skip(test).await {
        return;
    }
    let host = probe();
    let Some(kind) = host.best_per_pair_backend() else {
        let why = format!("no per-pair kernel impairment on this host:\n{host}");
        assert!(
            !std::env::var("CI").is_ok_and(|v| v == "true"),
            "{test}: CI=true but {why}"
        );
        eprintln!("SKIPPED {test}: {why}");
        return;
    };
    let mut m = Mission::up(test).await;
    let dir = tempdir();
    let status_path = dir.path().join("follow-status.json");
    let mut follower = Proc::spawn(
        "meshslam-sim",
        &[
            "impair-follow".to_owned(),
            "-p".to_owned(),
            m.project.clone(),
            "--status".to_owned(),
            status_path.display().to_string(),
            "--poll-ms".to_owned(),
            "200".to_owned(),
        ],
        &dir,
        "impair-follow.log",
    );
    let started = Instant::now();
    let first = wait_status(&status_path, &mut follower, Duration::from_secs(60)).await;
    let managed_after = started.elapsed();
    assert_eq!(
        first["backend"].as_str(),
        Some(format!("{kind:?}").as_str())
    );
    assert_eq!(first["pairs"].as_array().map(Vec::len), Some(15), "{first}");

    let mut ifaces = BTreeMap::new();
    for (node, service) in NODES {
        ifaces.insert(node, m.mesh_interface(service).await);
    }
    // Watch for 40 s: every table the follower applied is what the namespaces hold.
    let kind_name = format!("{kind:?}");
    let watch = Instant::now();
    let (mut checked, mut seqs, mut max_cut, mut max_lossy) = (0, Vec::new(), 0, 0);
    let mut saw_cut_pairs = BTreeMap::new();
    while watch.elapsed() < Duration::from_secs(40) {
        let before = read_status(&status_path).expect("status");
        let mut rules = BTreeMap::new();
        for (node, iface) in &ifaces {
            rules.insert(*node, radio_rules(iface).await);
        }
        let after = read_status(&status_path).expect("status");
        // A table being applied while the rules were read: the kernel may be between two.
        let settled = before["applying"].is_null() && after["applying"].is_null();
        if settled && before["seq"] == after["seq"] {
            let (cut, lossy) = check_rules(&after, &rules, &kind_name)
                .unwrap_or_else(|e| panic!("{test}: seq {}: {e}", after["seq"]));
            checked += 1;
            max_cut = max_cut.max(cut);
            max_lossy = max_lossy.max(lossy);
            for p in after["pairs"].as_array().into_iter().flatten() {
                if p["cut"].as_bool() == Some(true) {
                    let key = format!(
                        "{}-{}",
                        p["a"].as_str().unwrap_or(""),
                        p["b"].as_str().unwrap_or("")
                    );
                    *saw_cut_pairs.entry(key).or_insert(0u32) += 1;
                }
            }
            seqs.push(after["seq"].as_u64().unwrap_or(0));
        }
        assert!(
            follower.is_running(),
            "impair-follow exited:\n{}",
            follower.log_text()
        );
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
    assert!(checked >= 10, "only {checked} consistent snapshots in 40 s");
    seqs.dedup();
    assert!(seqs.len() >= 10, "the feed hardly moved: seqs {seqs:?}");
    // Mesh traffic really goes through the radio's per-peer classes: the console talks to
    // the relays, so its rules for some relay counted packets.
    let console_rules = radio_rules(&ifaces["console-0"]).await;
    let status = read_status(&status_path).expect("status");
    let classified: u64 = ["relay-1", "relay-2"]
        .iter()
        .filter_map(|r| {
            let ip = status["nodes"][r]["ip"].as_str()?;
            rule_packets(&console_rules, &format!("ip daddr {ip} meta priority set"))
        })
        .sum();
    assert!(
        classified > 0,
        "no console packet went through a relay's class:\n{console_rules}"
    );
    let last = read_status(&status_path).expect("status");

    // SIGTERM: the follower removes every rule it made.
    let pid = follower.child.id().expect("follower pid");
    run(
        "kill",
        &["-TERM", &pid.to_string()],
        &[],
        Duration::from_secs(5),
    )
    .await
    .expect("signal the follower");
    let exited = tokio::time::timeout(Duration::from_secs(15), follower.child.wait())
        .await
        .expect("impair-follow exits within 15 s of SIGTERM")
        .expect("wait");
    assert!(
        exited.success(),
        "impair-follow: {exited}\n{}",
        follower.log_text()
    );
    for (node, iface) in &ifaces {
        let left = radio_rules(iface).await;
        assert!(
            left.is_empty(),
            "{node} keeps radio rules after the follower stopped:\n{left}"
        );
    }
    eprintln!(
        "{test}: backend {kind:?} (delay applied: {}); follower managed all 6 nodes {managed_after:.2?} after start; \
         {checked} snapshots in 40 s matched the kernel rules ({} feed tables, {} node rule sets applied, {} failures, \
         last table applied in {:.1} ms); at most {max_cut} pairs cut and {max_lossy} lossy at once; cut pairs seen: {saw_cut_pairs:?}; \
         console packets through its relay classes: {classified}; every rule removed on SIGTERM",
        last["delay_applied"],
        seqs.len(),
        last["node_updates"],
        last["failures"],
        last["apply_ms"].as_f64().unwrap_or(0.0),
    );
}
