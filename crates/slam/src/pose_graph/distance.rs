//! Graph distance: the length of the shortest chain of constraints between vertices, where
//! a constraint from local SLAM counts as the distance it spans and an active loop closure
//! counts as zero. Local SLAM drifts with the distance travelled, so this is the growth
//! variable of the relative uncertainty of two vertices (Dijkstra, binary heap).

use super::{ConstraintKind, PoseGraph, VertexId};
use std::cmp::Reverse;
use std::collections::BinaryHeap;

/// Distance in metres of every vertex from `source` along active constraints (`f64::INFINITY`
/// when not connected); the search stops at `max_m`: farther vertices read as infinite.
#[must_use]
pub fn graph_distances_m(graph: &PoseGraph, source: VertexId, max_m: f64) -> Vec<f64> {
    let n = graph.num_vertices();
    let mut adjacency: Vec<Vec<(u32, f64)>> = vec![Vec::new(); n];
    for c in graph.constraints() {
        if !c.active {
            continue;
        }
        let length = match c.kind {
            ConstraintKind::LoopClosure => 0.0,
            _ => c.from_from_to.translation_norm_m(),
        };
        let (a, b) = (c.from.0 as usize, c.to.0 as usize);
        if a < n && b < n {
            adjacency[a].push((c.to.0, length));
            adjacency[b].push((c.from.0, length));
        }
    }
    let mut dist = vec![f64::INFINITY; n];
    let Some(d0) = dist.get_mut(source.0 as usize) else {
        return dist;
    };
    *d0 = 0.0;
    // Keys are non-negative finite f64: their bit patterns order like the values.
    let mut heap = BinaryHeap::new();
    heap.push(Reverse((0.0f64.to_bits(), source.0)));
    while let Some(Reverse((bits, v))) = heap.pop() {
        let d = f64::from_bits(bits);
        if d > dist[v as usize] {
            continue;
        }
        for &(w, length) in &adjacency[v as usize] {
            let nd = d + length;
            if nd < dist[w as usize] && nd <= max_m {
                dist[w as usize] = nd;
                heap.push(Reverse((nd.to_bits(), w)));
            }
        }
    }
    dist
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pose::Pose2;
    use crate::pose_graph::{Constraint, RobustKernel, diagonal_information};

    fn edge(from: u32, to: u32, x_m: f64, kind: ConstraintKind) -> Constraint {
        Constraint {
            from: VertexId(from),
            to: VertexId(to),
            from_from_to: Pose2::new(x_m, 0.0, 0.0),
            information: diagonal_information(1.0, 1.0),
            kernel: RobustKernel::None,
            kind,
            active: true,
        }
    }

    #[test]
    fn chain_distances_and_loop_shortcut() {
        let mut g = PoseGraph::new();
        for i in 0..5 {
            g.add_vertex(Pose2::new(f64::from(i), 0.0, 0.0), i == 0);
        }
        for i in 0..4 {
            g.add_constraint(edge(i, i + 1, 1.0, ConstraintKind::Consecutive))
                .unwrap();
        }
        let d = graph_distances_m(&g, VertexId(4), 100.0);
        assert_eq!(d, vec![4.0, 3.0, 2.0, 1.0, 0.0]);
        // A loop closure 0 <- 4 makes vertex 0 "near" 4, and 1 at distance 1.
        let id = g
            .add_constraint(edge(0, 4, 4.0, ConstraintKind::LoopClosure))
            .unwrap();
        let d = graph_distances_m(&g, VertexId(4), 100.0);
        assert_eq!(d, vec![0.0, 1.0, 2.0, 1.0, 0.0]);
        // Deactivated constraints do not count; the horizon cuts far vertices.
        g.set_active(id, false);
        let d = graph_distances_m(&g, VertexId(4), 2.5);
        assert_eq!(d[..2], [f64::INFINITY, f64::INFINITY]);
        assert_eq!(d[2..], [2.0, 1.0, 0.0]);
    }
}
