//! Issue 8's soak, shortened for CI: 4 robots and 2 relays for 120 simulated seconds with
//! the console's steady command stream. The invariants of the long run, not its figures:
//! every command the mesh scheduled reached the robot's core and was obeyed, and every
//! sub-map finished early enough reached every robot that stayed in reach of its
//! producer, none held twice (docs/benchmarks.md has the 16-robot, 30-minute run).

use meshslam_sim::soak::{SoakArgs, simulate};

#[test]
fn a_short_soak_loses_no_command_and_no_submap() {
    let _shared = crate::WALL_CLOCK.blocking_read();
    let r = simulate(&SoakArgs {
        robots: 4,
        relays: 2,
        duration_s: 120.0,
        ..SoakArgs::default()
    })
    .unwrap();
    let t = &r.teleop;
    // 2 commands per second from 5 s to 116 s, minus targets out of reach.
    assert!(t.sent > 150, "{t:?}");
    assert!(t.sent_teleop > 60, "{t:?}");
    assert!(t.scheduled > 100, "{t:?}");
    assert_eq!(t.lost, 0, "{t:?}");
    assert_eq!(t.delivered, t.scheduled, "{t:?}");
    assert_eq!(t.rejected, 0, "a teleop expired on the way: {t:?}");
    let s = &r.submaps;
    assert!(s.finished >= 8, "{s:?}");
    assert!(s.owed > 0, "nothing to check: {s:?}");
    assert_eq!(s.lost, 0, "{s:?}");
    assert_eq!(s.conflicts, 0, "{s:?}");
    assert!(s.master.is_some(), "{s:?}");
    // Under sub-map traffic: the mesh carried sub-maps while the commands went through.
    assert!(r.submap_bytes_delivered > 100_000, "{r:?}");
    // A memory sample per simulated minute plus the last one.
    assert!(r.rss.len() >= 3, "{:?}", r.rss);
}
