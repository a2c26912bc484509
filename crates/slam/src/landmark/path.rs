//! A particle's trajectory as a persistent linked list shared with its ancestors, so
//! resampling copies one pointer, not the path.

use crate::pose::Pose2;
use std::sync::Arc;

/// One sampled pose of a particle's path, with the odometry dead-reckoning pose at the same
/// instant (useful to interpolate between samples and to compare with odometry alone).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PathPoint {
    pub stamp_ns: u64,
    pub map_from_robot: Pose2,
    pub odom_from_robot: Pose2,
}

#[derive(Debug)]
pub(crate) struct PathNode {
    pub point: PathPoint,
    pub parent: Option<Arc<PathNode>>,
}

impl Drop for PathNode {
    // Iterative drop: a long uniquely owned chain would otherwise recurse once per node.
    fn drop(&mut self) {
        let mut next = self.parent.take();
        while let Some(node) = next {
            match Arc::try_unwrap(node) {
                Ok(mut owned) => next = owned.parent.take(),
                Err(_) => break,
            }
        }
    }
}

/// Oldest first.
pub(crate) fn collect(head: Option<&Arc<PathNode>>) -> Vec<PathPoint> {
    let mut points = Vec::new();
    let mut cursor = head;
    while let Some(node) = cursor {
        points.push(node.point);
        cursor = node.parent.as_ref();
    }
    points.reverse();
    points
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn long_chain_drops_without_overflow_and_collects_in_order() {
        let mut head: Option<Arc<PathNode>> = None;
        for i in 0..200_000u64 {
            let point = PathPoint {
                stamp_ns: i,
                map_from_robot: Pose2::IDENTITY,
                odom_from_robot: Pose2::IDENTITY,
            };
            head = Some(Arc::new(PathNode {
                point,
                parent: head,
            }));
        }
        let points = collect(head.as_ref());
        assert_eq!(points.len(), 200_000);
        assert!(points.windows(2).all(|w| w[0].stamp_ns < w[1].stamp_ns));
        drop(head);
    }
}
