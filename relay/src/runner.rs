//! The relay's run loop.

use std::future::Future;
use std::time::{Duration, Instant};

use meshslam_wire::{Envelope, MissionId, NodeId, encode, keys};
use tracing::{debug, error, info, warn};
use zenoh::qos::{CongestionControl, Priority};

use crate::config::{RelayConfig, check_mission};
use crate::error::{ConfigError, RunError};
use crate::mesh::{MeshMode, open_with_config};
use crate::telemetry::{NeighbourBook, query_transports, telemetry};

/// Runs the relay until `shutdown` resolves.
pub async fn run(
    config: RelayConfig,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<(), RunError> {
    config.validate()?;
    let mission = check_mission(&config.mission)?;
    let me = NodeId::Relay(config.relay_id);
    let mut zconfig = config
        .mesh
        .zenoh_config(MeshMode::Router, &config.region_name())?;
    // The admin space is read for our own link counters (see telemetry.rs).
    for (key, value) in [
        ("adminspace/enabled", "true"),
        ("adminspace/permissions/read", "true"),
    ] {
        zconfig
            .insert_json5(key, value)
            .map_err(|e| ConfigError::invalid(format!("zenoh:{key}"), e.to_string()))?;
    }
    let session = open_with_config(&config.mesh, zconfig).await?;
    let zid = session.zid().to_string();
    let locators = session.info().locators().await;
    info!(relay = config.relay_id, %mission, %zid, ?locators, region = config.region_name(), "relay up");

    let result = serve(&config, &mission, me, &session, &zid, shutdown).await;
    if let Err(err) = session.close().await {
        warn!(%err, "closing the Zenoh session failed");
    }
    info!(relay = config.relay_id, "relay stopped");
    result
}

async fn serve(
    config: &RelayConfig,
    mission: &MissionId,
    me: NodeId,
    session: &zenoh::Session,
    zid: &str,
    shutdown: impl Future<Output = ()> + Send,
) -> Result<(), RunError> {
    let token = session
        .liveliness()
        .declare_token(keys::alive(mission, me))
        .await
        .map_err(|e| RunError::zenoh("declare liveliness token", e))?;
    let publisher = session
        .declare_publisher(keys::relay_telemetry(mission, config.relay_id))
        .congestion_control(CongestionControl::Drop)
        .priority(Priority::DataLow)
        .await
        .map_err(|e| RunError::zenoh("declare telemetry publisher", e))?;
    let started = Instant::now();
    let mut book = NeighbourBook::default();
    let mut seq = 0_u64;
    let mut ticker = tokio::time::interval(Duration::from_millis(config.telemetry_period_ms));
    ticker.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
    tokio::pin!(shutdown);
    loop {
        tokio::select! {
            () = &mut shutdown => break,
            _ = ticker.tick() => {}
        }
        let open = query_transports(session).await;
        let uptime_ns = u64::try_from(started.elapsed().as_nanos()).unwrap_or(u64::MAX);
        let stamp_ns = wall_ns();
        book.update(stamp_ns, &open);
        let msg = telemetry(zid, uptime_ns, &book);
        debug!(neighbours = msg.neighbours.len(), "telemetry");
        let env = Envelope::new(me, seq, stamp_ns, msg);
        seq += 1;
        match encode(&env) {
            Ok(bytes) => {
                if let Err(err) = publisher.put(bytes).await {
                    error!(%err, "telemetry publish failed; this round is lost");
                }
            }
            Err(err) => error!(%err, "telemetry does not encode; this round is lost"),
        }
    }
    if let Err(err) = token.undeclare().await {
        warn!(%err, "undeclaring the liveliness token failed");
    }
    Ok(())
}

fn wall_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
}
