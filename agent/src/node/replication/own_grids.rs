//! The robot's own finished sub-maps as local SLAM's archive
//! ([`meshslam_slam::slam::FinishedGridArchive`]): replication stores every own sub-map in
//! its exact form, so local SLAM may drop a finished grid once it is stored and rebuild it
//! from the store, bit for bit, when loop closure or the map render needs it.

use std::sync::Arc;

use meshslam_slam::grid::OccupancyGrid;
use meshslam_slam::slam::FinishedGridArchive;
use meshslam_slam::submap::SubmapIndex as SlamIndex;
use meshslam_wire::chunking::reassemble;
use meshslam_wire::{RobotId, SubmapId};

use super::{SubmapArchive, finished_cells};

/// Local SLAM's sub-map `k` is the wire's `seq_base + k` of this robot.
#[derive(Debug, Clone)]
pub struct OwnGrids {
    archive: Arc<dyn SubmapArchive>,
    robot: RobotId,
    seq_base: u32,
}

impl OwnGrids {
    pub fn new(archive: Arc<dyn SubmapArchive>, robot: RobotId, seq_base: u32) -> Self {
        Self {
            archive,
            robot,
            seq_base,
        }
    }

    fn id(&self, index: SlamIndex) -> SubmapId {
        SubmapId {
            robot: self.robot,
            seq: self.seq_base.saturating_add(index.0),
        }
    }
}

impl FinishedGridArchive for OwnGrids {
    fn is_stored(&self, index: SlamIndex) -> bool {
        self.archive.is_stored(self.id(index))
    }

    fn load(&self, index: SlamIndex) -> Option<OccupancyGrid> {
        let id = self.id(index);
        let chunks = match self.archive.load(id) {
            Ok(c) => c,
            Err(err) => {
                // A damaged entry is fetched again from a peer by replication.
                tracing::warn!(%err, "own finished sub-map not readable from the store");
                return None;
            }
        };
        match reassemble(&chunks) {
            Ok(s) if s.id == id => Some(finished_cells(&s).to_grid()),
            Ok(s) => {
                tracing::warn!(
                    seq = id.seq,
                    stored_robot = s.id.robot.0,
                    stored_seq = s.id.seq,
                    "store entry holds another sub-map"
                );
                None
            }
            Err(err) => {
                tracing::warn!(%err, seq = id.seq, "own finished sub-map's stored chunks do not assemble");
                None
            }
        }
    }
}
