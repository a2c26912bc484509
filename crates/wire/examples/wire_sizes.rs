//! Prints the bytes on the wire of every message type for typical content (the table in
//! docs/wire.md): `cargo run -p meshslam-wire --example wire_sizes`.

use meshslam_wire::msg::submap::MAX_CHUNK_CELL_BYTES;
use meshslam_wire::*;

fn row<P: Message>(what: &str, sender: NodeId, payload: P) -> Result<usize, WireError> {
    let env = Envelope::new(sender, 123_456, 1_765_650_000_123_456_789, payload);
    let bytes = encode(&env)?;
    let payload_len = postcard::to_stdvec(&env.payload)
        .map_err(WireError::from)?
        .len();
    let cobs = encode_cobs(&env)?.len();
    println!(
        "| {:?} | {what} | {} | {} | {} |",
        P::KIND,
        bytes.len(),
        payload_len,
        cobs
    );
    Ok(bytes.len())
}

fn main() -> Result<(), WireError> {
    let robot = NodeId::Robot(RobotId(3));
    println!("| kind | typical content | envelope bytes | payload bytes | COBS frame bytes |");
    println!("|---|---|---:|---:|---:|");
    let sample_scan = samples::laser_scan_181();
    let no_return = sample_scan.ranges.iter().filter(|&&q| q == 0).count();
    let scan = row(
        &format!("181 beams, 1°, 81 m max (5 mm steps), 12 x 8 m room, {no_return} no return"),
        robot,
        sample_scan,
    )?;
    let odom = row("pose + twist", robot, samples::odometry())?;
    row("yaw rate", robot, samples::gyro())?;
    row("16-sonar ring layout, 5 m", robot, samples::sonar_ring_16())?;
    row(
        "pose + 3x3 covariance, global frame",
        robot,
        samples::pose_estimate(),
    )?;
    let submap = samples::submap_10k();
    let chunks = split(&submap, MAX_CHUNK_CELL_BYTES)?;
    let n_chunks = chunks.len();
    for c in chunks {
        row(
            "10 000-cell (100 x 100, 5 cm) sub-map, one chunk, deflated",
            robot,
            c,
        )?;
    }
    row("3 link summaries, map version", robot, samples::status())?;
    row(
        "teleop twist + expiry",
        NodeId::Console(1),
        samples::teleop(),
    )?;
    row("mission: go to point", NodeId::Console(1), samples::go_to())?;
    row("one link", NodeId::Simulator, samples::link_quality())?;
    row("victim, no note", robot, samples::object_of_interest())?;
    row("4 neighbours", NodeId::Relay(1), samples::relay_telemetry())?;
    let compressed = submap.compress().len();
    let known = submap.log_odds().iter().filter(|&&c| c != 0).count();
    println!();
    println!(
        "sub-map: 10000 cells ({known} known) -> {compressed} compressed bytes ({:.1}x), \
         {n_chunks} chunk(s)",
        10_000.0 / compressed as f64
    );
    println!(
        "one robot, scans at 10 Hz + odometry at 20 Hz: {} B/s of envelopes ({:.1} kbit/s) \
         before Zenoh framing",
        scan * 10 + odom * 20,
        (scan * 10 + odom * 20) as f64 * 8.0 / 1000.0
    );
    Ok(())
}
