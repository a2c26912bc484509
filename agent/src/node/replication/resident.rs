//! Which held sub-maps have their body in memory, in order of last use, and how many bytes
//! that is: what replication evicts from, least recently used first. The order is a
//! counter of uses, not a clock, so a lockstep run evicts the same sub-maps every time.

use std::collections::BTreeMap;

use meshslam_wire::SubmapId;

#[derive(Debug, Default)]
pub(super) struct Resident {
    uses: u64,
    /// id -> (last use, bytes).
    by_id: BTreeMap<SubmapId, (u64, u64)>,
    /// last use -> id.
    order: BTreeMap<u64, SubmapId>,
    bytes: u64,
}

impl Resident {
    /// `id` is in memory with `bytes` and was used now.
    pub(super) fn touch(&mut self, id: SubmapId, bytes: u64) {
        self.remove(id);
        self.uses += 1;
        self.by_id.insert(id, (self.uses, bytes));
        self.order.insert(self.uses, id);
        self.bytes += bytes;
    }

    /// `id` left memory (evicted or no longer held).
    pub(super) fn remove(&mut self, id: SubmapId) {
        if let Some((used, bytes)) = self.by_id.remove(&id) {
            self.order.remove(&used);
            self.bytes -= bytes;
        }
    }

    /// Bytes of the bodies in memory.
    pub(super) fn bytes(&self) -> u64 {
        self.bytes
    }

    pub(super) fn len(&self) -> usize {
        self.by_id.len()
    }

    /// Resident ids, least recently used first.
    pub(super) fn oldest_first(&self) -> Vec<SubmapId> {
        self.order.values().copied().collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use meshslam_wire::RobotId;

    fn id(seq: u32) -> SubmapId {
        SubmapId {
            robot: RobotId(1),
            seq,
        }
    }

    #[test]
    fn keeps_use_order_and_bytes() {
        let mut r = Resident::default();
        r.touch(id(1), 10);
        r.touch(id(2), 20);
        r.touch(id(3), 30);
        r.touch(id(1), 10);
        assert_eq!(r.bytes(), 60);
        assert_eq!(r.oldest_first(), vec![id(2), id(3), id(1)]);
        r.remove(id(3));
        r.remove(id(9));
        assert_eq!((r.bytes(), r.len()), (30, 2));
        assert_eq!(r.oldest_first(), vec![id(2), id(1)]);
    }
}
