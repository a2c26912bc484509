//! "No sub-map lost, none duplicated, every finished sub-map present", read from the agents'
//! own sub-map stores: each agent's store volume is copied from the host (the live store is
//! never opened) and the copy opened with the agent's `SubmapStore`, which verifies every
//! entry's checksum and quarantines a second content for one (robot, index).

use std::collections::{BTreeMap, BTreeSet};
use std::time::{Duration, Instant};

use meshslam_agent::store::SubmapStore;

use super::{Mission, run};
use crate::support::tempdir;

/// (robot, index) of every sub-map one store holds.
pub(super) type Keys = BTreeSet<(u32, u32)>;

impl Mission {
    /// The host path of this project's volume `volume`.
    async fn volume_path(&self, volume: &str) -> String {
        let name = format!("{}_{volume}", self.project);
        run(
            "docker",
            &["volume", "inspect", "-f", "{{.Mountpoint}}", &name],
            &[],
            Duration::from_secs(30),
        )
        .await
        .unwrap_or_else(|e| panic!("{e}"))
        .trim()
        .to_owned()
    }

    /// The sub-maps agent `robot`'s store holds now (a verified copy).
    pub(super) async fn store_keys(&self, robot: u16) -> Keys {
        let live = self.volume_path(&format!("agent-{robot}-store")).await;
        let copy = tempdir();
        let dst = copy.path().join("store");
        std::fs::create_dir_all(&dst).expect("create the copy");
        // Only finished entries: `objects/` holds renamed (complete) files alone.
        run(
            "cp",
            &["-a", &format!("{live}/objects"), &dst.display().to_string()],
            &[],
            Duration::from_secs(60),
        )
        .await
        .unwrap_or_else(|e| panic!("copy agent {robot}'s store: {e}"));
        let (store, report) = SubmapStore::open(&dst)
            .unwrap_or_else(|e| panic!("open agent {robot}'s store copy: {e}"));
        assert!(
            report.quarantined.is_empty(),
            "agent {robot}'s store has bad or duplicated entries: {:?}",
            report.quarantined
        );
        store.index().keys().map(|k| (k.robot, k.index)).collect()
    }
}

/// Gaps in each robot's own numbering within `all` (a lost sub-map shows as one).
fn gaps(all: &Keys) -> BTreeMap<u32, Vec<u32>> {
    let mut by_robot: BTreeMap<u32, Vec<u32>> = BTreeMap::new();
    for (r, i) in all {
        by_robot.entry(*r).or_default().push(*i);
    }
    by_robot
        .into_iter()
        .filter_map(|(r, idx)| {
            let (lo, hi) = (*idx.first()?, *idx.last()?);
            let missing: Vec<u32> = (lo..=hi)
                .filter(|i| idx.binary_search(i).is_err())
                .collect();
            (!missing.is_empty()).then_some((r, missing))
        })
        .collect()
}

/// Waits until all three agents' stores hold the same sub-maps, with no gap in any robot's
/// numbering (while the robots keep mapping, a sub-map finished a moment ago may still be
/// on its way: the check is retried). Returns how many sub-maps each holds, per robot, and
/// the time it took.
pub(super) async fn wait_every_submap_everywhere(
    m: &Mission,
    within: Duration,
) -> (BTreeMap<u32, usize>, Duration) {
    let start = Instant::now();
    loop {
        let mut stores = Vec::new();
        for robot in [1, 2, 3] {
            stores.push(m.store_keys(robot).await);
        }
        let union: Keys = stores.iter().flatten().copied().collect();
        let gaps = gaps(&union);
        let same = stores.iter().all(|s| *s == union);
        if same && gaps.is_empty() && !union.is_empty() {
            let mut per_robot = BTreeMap::new();
            for (r, _) in &union {
                *per_robot.entry(*r).or_insert(0) += 1;
            }
            return (per_robot, start.elapsed());
        }
        if start.elapsed() >= within {
            let missing: Vec<(usize, Vec<&(u32, u32)>)> = stores
                .iter()
                .enumerate()
                .map(|(i, s)| (i + 1, union.difference(s).collect()))
                .collect();
            panic!(
                "after {within:?} the agents' stores still differ: {} sub-maps in all; \
                 missing per agent {missing:?}; gaps in the numbering {gaps:?}",
                union.len()
            );
        }
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_gap_in_a_robots_numbering_is_found() {
        let keys: Keys = [(1, 0), (1, 1), (1, 3), (2, 0), (2, 1)]
            .into_iter()
            .collect();
        assert_eq!(gaps(&keys), BTreeMap::from([(1, vec![2])]));
        assert!(gaps(&[(3, 4), (3, 5)].into_iter().collect()).is_empty());
    }
}
