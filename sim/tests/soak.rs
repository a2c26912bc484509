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

/// Every held sub-map's body leaves memory once stored (a cache of 0 bytes): the robots
/// serve peers and the master merges from their stores, and the run is the same as with
/// everything in memory (commands, sub-map audit, sub-map traffic byte for byte); every
/// held sub-map reads back at the end.
#[test]
fn a_soak_from_the_stores_is_the_soak_in_memory() {
    let _shared = crate::WALL_CLOCK.blocking_read();
    let args = SoakArgs {
        robots: 3,
        relays: 1,
        duration_s: 50.0,
        settle_s: 15.0,
        sample_s: 25.0,
        ..SoakArgs::default()
    };
    let stored = simulate(&SoakArgs {
        cache_kib: 0,
        ..args.clone()
    })
    .unwrap();
    let memory = simulate(&SoakArgs {
        no_store: true,
        ..args
    })
    .unwrap();
    assert_eq!(stored.teleop, memory.teleop);
    assert_eq!(stored.submaps, memory.submaps);
    assert_eq!(stored.submap_bytes_delivered, memory.submap_bytes_delivered);
    assert!(memory.store.is_none());
    let st = stored.store.unwrap();
    assert!(stored.submaps.copies > 0, "{:?}", stored.submaps);
    assert_eq!(st.stored, stored.submaps.copies, "{st:?}");
    assert!(
        st.evicted > 0 && st.evicted <= st.stored + st.reloaded,
        "{st:?}"
    );
    assert_eq!((st.verified, st.unreadable), (stored.submaps.copies, 0));
    assert_eq!((st.write_failures, st.archive_lost), (0, 0), "{st:?}");
    // Mostly index entries left in memory at the end.
    let (s, m) = (stored.rss.last().unwrap(), memory.rss.last().unwrap());
    assert!(
        s.parts.replication_mib * 2.0 < m.parts.replication_mib,
        "{s:?} vs {m:?}"
    );
}
