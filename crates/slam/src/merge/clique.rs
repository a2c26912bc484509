//! Maximum clique of a small undirected graph, for pairwise consistency maximisation.
//!
//! Exact: Carraghan-Pardalos branch and bound (vertices in a fixed order, a branch is cut
//! when its size plus the candidates left cannot beat the best), with a node budget. Ties
//! between cliques of the same size go to the larger total weight, then to the
//! lexicographically smaller vertex list, so the answer is a function of the graph alone.
//! Greedy (beyond the exact bound): from every vertex, grow a clique by adding the
//! remaining vertex of highest degree adjacent to all members; keep the best by the same
//! order.

/// An undirected graph as a symmetric adjacency matrix with vertex weights.
#[derive(Debug, Clone)]
pub struct ConsistencyGraph {
    adjacent: Vec<Vec<bool>>,
    weights: Vec<f64>,
}

impl ConsistencyGraph {
    /// `n` isolated vertices with the given weights.
    #[must_use]
    pub fn new(weights: Vec<f64>) -> Self {
        let n = weights.len();
        Self {
            adjacent: vec![vec![false; n]; n],
            weights,
        }
    }

    pub fn connect(&mut self, i: usize, j: usize) {
        if i != j && i < self.weights.len() && j < self.weights.len() {
            self.adjacent[i][j] = true;
            self.adjacent[j][i] = true;
        }
    }

    #[must_use]
    pub fn len(&self) -> usize {
        self.weights.len()
    }

    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.weights.is_empty()
    }

    fn degree(&self, i: usize) -> usize {
        self.adjacent[i].iter().filter(|&&a| a).count()
    }

    fn weight_of(&self, clique: &[usize]) -> f64 {
        clique.iter().map(|&i| self.weights[i]).sum()
    }

    /// True when `candidate` beats `best` (size, then weight, then smaller ids).
    fn better(&self, candidate: &[usize], best: &[usize]) -> bool {
        if candidate.len() != best.len() {
            return candidate.len() > best.len();
        }
        let (wc, wb) = (self.weight_of(candidate), self.weight_of(best));
        if (wc - wb).abs() > 1e-12 {
            return wc > wb;
        }
        let mut c = candidate.to_vec();
        let mut b = best.to_vec();
        c.sort_unstable();
        b.sort_unstable();
        c < b
    }
}

/// The maximum clique, exact when the graph has at most `exact_max` vertices (within
/// `node_budget` search nodes), greedy otherwise. Sorted vertex indices.
#[must_use]
pub fn maximum_clique(graph: &ConsistencyGraph, exact_max: usize, node_budget: u64) -> Vec<usize> {
    let mut best = greedy(graph);
    if graph.len() <= exact_max {
        let mut nodes = 0u64;
        let all: Vec<usize> = (0..graph.len()).collect();
        let mut current = Vec::new();
        expand(
            graph,
            &mut current,
            &all,
            &mut best,
            &mut nodes,
            node_budget,
        );
    }
    best.sort_unstable();
    best
}

fn expand(
    graph: &ConsistencyGraph,
    current: &mut Vec<usize>,
    candidates: &[usize],
    best: &mut Vec<usize>,
    nodes: &mut u64,
    budget: u64,
) {
    if candidates.is_empty() {
        if graph.better(current, best) {
            best.clone_from(current);
        }
        return;
    }
    for (k, &v) in candidates.iter().enumerate() {
        *nodes += 1;
        if *nodes > budget {
            return;
        }
        // Even taking every remaining candidate cannot reach the best size.
        if current.len() + (candidates.len() - k) < best.len() {
            return;
        }
        current.push(v);
        let next: Vec<usize> = candidates[k + 1..]
            .iter()
            .copied()
            .filter(|&u| graph.adjacent[v][u])
            .collect();
        expand(graph, current, &next, best, nodes, budget);
        current.pop();
    }
}

fn greedy(graph: &ConsistencyGraph) -> Vec<usize> {
    let n = graph.len();
    let degrees: Vec<usize> = (0..n).map(|i| graph.degree(i)).collect();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by(|&a, &b| degrees[b].cmp(&degrees[a]).then(a.cmp(&b)));
    let mut best: Vec<usize> = Vec::new();
    for &seed in &order {
        let mut clique = vec![seed];
        for &u in &order {
            if u != seed && clique.iter().all(|&v| graph.adjacent[v][u]) {
                clique.push(u);
            }
        }
        if graph.better(&clique, &best) {
            best = clique;
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;

    fn graph(n: usize, edges: &[(usize, usize)]) -> ConsistencyGraph {
        let mut g = ConsistencyGraph::new(vec![1.0; n]);
        for &(i, j) in edges {
            g.connect(i, j);
        }
        g
    }

    #[test]
    fn finds_the_largest_clique_where_greedy_is_fooled() {
        // Vertex 0 has the highest degree but lies in no 4-clique; {3, 4, 5, 6} is one.
        let mut edges = vec![(0, 1), (0, 2), (0, 3), (0, 7), (0, 8), (1, 2)];
        for (i, j) in [(3, 4), (3, 5), (3, 6), (4, 5), (4, 6), (5, 6)] {
            edges.push((i, j));
        }
        let g = graph(9, &edges);
        assert_eq!(maximum_clique(&g, 64, 1_000_000), vec![3, 4, 5, 6]);
    }

    #[test]
    fn ties_go_to_the_heavier_clique() {
        let mut g = ConsistencyGraph::new(vec![1.0, 1.0, 2.0, 2.0]);
        g.connect(0, 1);
        g.connect(2, 3);
        assert_eq!(maximum_clique(&g, 64, 1_000), vec![2, 3]);
        assert_eq!(maximum_clique(&g, 0, 1_000), vec![2, 3]);
    }

    #[test]
    fn isolated_vertices_give_a_single_vertex() {
        let g = graph(3, &[]);
        assert_eq!(maximum_clique(&g, 64, 1_000), vec![0]);
        assert!(maximum_clique(&graph(0, &[]), 64, 1_000).is_empty());
    }
}
