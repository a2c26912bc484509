//! The main job, shortened: a relay, three agents and the observer in-process for 3 s.

use meshslam_sim::mission::{MissionArgs, simulate};

#[test]
fn short_mission_runs_cleanly_through_the_relay() {
    let args = MissionArgs {
        robots: 3,
        duration_s: 3,
        seed: 1,
    };
    let report = simulate(&args).unwrap();
    report.check().unwrap();
    assert_eq!(report.agents.len(), 3);
    for robot in 1..=3_u16 {
        let seen = &report.observed.robots[&robot];
        // 10 Hz poses and scans for ~3 s (minus start-up): far more than a handful.
        assert!(
            seen.poses >= 10 && seen.scans >= 10,
            "robot {robot}: {seen:?}"
        );
        assert!(!seen.latencies_ns.is_empty());
    }
    // The relay's telemetry lists its neighbours: three agents and the observer.
    let telemetry = report
        .observed
        .relay_telemetry
        .get(&1)
        .expect("relay 1 telemetry");
    assert!(telemetry.neighbours.len() >= 4, "{telemetry:?}");
}
