//! Multi-hop view of a link table: who can reach whom, through which routers.
//!
//! Zenoh peers do not relay for each other; routers (relays, robots carrying a relay) do.
//! So `a` reaches `b` when an up link joins them directly, or a path of up links does
//! whose intermediate nodes are all routers.

use std::cmp::Ordering;
use std::collections::{BinaryHeap, VecDeque};

use super::{LinkTable, RadioError};

/// The best multi-hop path between two nodes.
#[derive(Debug, Clone, PartialEq)]
pub struct Route {
    /// Nodes from source to destination, both included.
    pub nodes: Vec<usize>,
    /// Sum of the hops' latencies.
    pub latency_ms: f64,
    /// End-to-end loss: 1 - product of the hops' delivery ratios.
    pub loss: f64,
    /// Bottleneck rate.
    pub rate_kbps: f64,
}

/// Reachability and partitions of one tick's links.
#[derive(Debug, Clone)]
pub struct Topology {
    node_count: usize,
    is_router: Vec<bool>,
    /// Up neighbours of each node.
    neighbours: Vec<Vec<usize>>,
    /// Row-major `node_count x node_count` reachability.
    reach: Vec<bool>,
}

impl Topology {
    /// `is_router[i]`: node `i` relays for others.
    pub fn new(links: &LinkTable, is_router: &[bool]) -> Result<Self, RadioError> {
        let n = links.node_count();
        if is_router.len() != n {
            return Err(RadioError::Length {
                what: "is_router",
                expected: n,
                got: is_router.len(),
            });
        }
        let mut neighbours = vec![Vec::new(); n];
        for (a, b, l) in links.pairs() {
            if l.up {
                neighbours[a].push(b);
                neighbours[b].push(a);
            }
        }
        let mut reach = vec![false; n * n];
        let mut queue = VecDeque::new();
        for src in 0..n {
            let row = &mut reach[src * n..(src + 1) * n];
            row[src] = true;
            queue.clear();
            queue.push_back(src);
            while let Some(u) = queue.pop_front() {
                for &v in &neighbours[u] {
                    if !row[v] {
                        row[v] = true;
                        if is_router[v] {
                            queue.push_back(v);
                        }
                    }
                }
            }
        }
        Ok(Self {
            node_count: n,
            is_router: is_router.to_vec(),
            neighbours,
            reach,
        })
    }

    /// Whether `a` and `b` can exchange messages (directly or through routers).
    pub fn reachable(&self, a: usize, b: usize) -> bool {
        a < self.node_count && b < self.node_count && self.reach[a * self.node_count + b]
    }

    /// Groups of nodes joined by reachability (transitively), each sorted, ordered by
    /// their smallest node. A node with no link is a group of its own.
    pub fn partitions(&self) -> Vec<Vec<usize>> {
        let n = self.node_count;
        let mut group = vec![usize::MAX; n];
        let mut groups = Vec::new();
        for start in 0..n {
            if group[start] != usize::MAX {
                continue;
            }
            let id = groups.len();
            let mut members = vec![start];
            group[start] = id;
            let mut i = 0;
            while i < members.len() {
                let u = members[i];
                i += 1;
                let row = &self.reach[u * n..(u + 1) * n];
                for (v, g) in group.iter_mut().enumerate() {
                    if *g == usize::MAX && row[v] {
                        *g = id;
                        members.push(v);
                    }
                }
            }
            members.sort_unstable();
            groups.push(members);
        }
        groups
    }

    /// Lowest-latency path from `a` to `b` through routers, with its end-to-end figures.
    pub fn route(&self, links: &LinkTable, a: usize, b: usize) -> Option<Route> {
        let n = self.node_count;
        if !self.reachable(a, b) || links.node_count() != n {
            return None;
        }
        let mut dist = vec![f64::INFINITY; n];
        let mut prev = vec![usize::MAX; n];
        let mut heap = BinaryHeap::new();
        dist[a] = 0.0;
        heap.push(Entry(0.0, a));
        while let Some(Entry(d, u)) = heap.pop() {
            if d > dist[u] {
                continue;
            }
            if u == b {
                break;
            }
            if u != a && !self.is_router[u] {
                continue;
            }
            for &v in &self.neighbours[u] {
                let Some(l) = links.get(u, v) else { continue };
                let nd = d + l.latency_ms;
                if nd < dist[v] {
                    dist[v] = nd;
                    prev[v] = u;
                    heap.push(Entry(nd, v));
                }
            }
        }
        if a != b && prev[b] == usize::MAX {
            return None;
        }
        let mut nodes = vec![b];
        while let Some(&last) = nodes.last() {
            if last == a {
                break;
            }
            nodes.push(prev[last]);
        }
        nodes.reverse();
        let mut delivery = 1.0;
        let mut rate_kbps = f64::INFINITY;
        for w in nodes.windows(2) {
            if let Some(l) = links.get(w[0], w[1]) {
                delivery *= 1.0 - l.loss;
                rate_kbps = rate_kbps.min(l.rate_kbps);
            }
        }
        Some(Route {
            nodes,
            latency_ms: dist[b],
            loss: 1.0 - delivery,
            rate_kbps,
        })
    }
}

/// Min-heap entry on latency.
#[derive(Debug, PartialEq)]
struct Entry(f64, usize);

impl Eq for Entry {}

impl Ord for Entry {
    fn cmp(&self, other: &Self) -> Ordering {
        other
            .0
            .total_cmp(&self.0)
            .then_with(|| other.1.cmp(&self.1))
    }
}

impl PartialOrd for Entry {
    fn partial_cmp(&self, other: &Self) -> Option<Ordering> {
        Some(self.cmp(other))
    }
}
