//! The radio model over all pairs of nodes, one tick at a time.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use super::config::RateStep;
use super::link::{Link, link_budget, quality};
use super::{RadioConfig, RadioEnvironment, RadioError};

/// Index of the unordered pair {a, b} (a != b) in a [`LinkTable`]: pairs are stored by
/// their larger index first, so appending nodes keeps every existing pair's index.
pub fn pair_index(a: usize, b: usize) -> usize {
    let (lo, hi) = if a < b { (a, b) } else { (b, a) };
    hi * (hi - 1) / 2 + lo
}

/// Link quality of every pair of nodes at one tick.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LinkTable {
    node_count: usize,
    links: Vec<Link>,
}

impl LinkTable {
    pub fn node_count(&self) -> usize {
        self.node_count
    }

    /// The link between `a` and `b`; `None` when `a == b` or either is out of range.
    pub fn get(&self, a: usize, b: usize) -> Option<&Link> {
        if a == b || a >= self.node_count || b >= self.node_count {
            return None;
        }
        self.links.get(pair_index(a, b))
    }

    pub fn get_mut(&mut self, a: usize, b: usize) -> Option<&mut Link> {
        if a == b || a >= self.node_count || b >= self.node_count {
            return None;
        }
        self.links.get_mut(pair_index(a, b))
    }

    /// Every pair `(a, b, link)` with `a < b`.
    pub fn pairs(&self) -> impl Iterator<Item = (usize, usize, &Link)> + '_ {
        (1..self.node_count)
            .flat_map(|hi| (0..hi).map(move |lo| (lo, hi)))
            .zip(self.links.iter())
            .map(|((a, b), l)| (a, b, l))
    }

    /// Cuts every link of `node` (a dead or switched-off node).
    pub fn cut_node(&mut self, node: usize) {
        for other in 0..self.node_count {
            if let Some(l) = self.get_mut(node, other) {
                *l = l.cut();
            }
        }
    }
}

/// Per-pair state carried from tick to tick.
#[derive(Debug, Clone, Copy, Default)]
struct PairState {
    up: bool,
    seen: bool,
    shadow_db: f64,
}

/// The radio model: call [`RadioModel::tick`] with every node's position once a tick.
/// Deterministic for a given seed and input sequence.
#[derive(Debug)]
pub struct RadioModel {
    config: RadioConfig,
    table_desc: Vec<RateStep>,
    rng: ChaCha8Rng,
    state: Vec<PairState>,
    table: LinkTable,
}

impl RadioModel {
    pub fn new(config: RadioConfig, seed: u64) -> Result<Self, RadioError> {
        config.validate()?;
        Ok(Self {
            table_desc: config.sorted_rate_table(),
            config,
            rng: ChaCha8Rng::seed_from_u64(seed),
            state: Vec::new(),
            table: LinkTable::default(),
        })
    }

    pub fn config(&self) -> &RadioConfig {
        &self.config
    }

    /// The table of the last tick.
    pub fn links(&self) -> &LinkTable {
        &self.table
    }

    /// Recomputes every pair for the nodes at `positions_m` (index = node). Nodes may be
    /// appended between ticks (a dropped relay); their pairs start fresh.
    pub fn tick(
        &mut self,
        env: &dyn RadioEnvironment,
        positions_m: &[[f64; 2]],
    ) -> Result<&LinkTable, RadioError> {
        if let Some((index, p)) = positions_m
            .iter()
            .enumerate()
            .find(|(_, p)| !(p[0].is_finite() && p[1].is_finite()))
        {
            return Err(RadioError::BadPosition {
                index,
                position_m: *p,
            });
        }
        let n = positions_m.len();
        let pairs = n * n.saturating_sub(1) / 2;
        self.state.resize(pairs, PairState::default());
        self.table.links.clear();
        self.table.links.reserve(pairs);
        self.table.node_count = n;
        let sigma = self.config.shadow_sigma_db;
        let rho = self.config.shadow_correlation;
        let innovation = (1.0 - rho * rho).sqrt();
        let down_dbm = self.config.sensitivity_dbm;
        let up_dbm = down_dbm + self.config.hysteresis_db;
        for hi in 1..n {
            for lo in 0..hi {
                let (a, b) = (positions_m[lo], positions_m[hi]);
                let distance_m = (a[0] - b[0]).hypot(a[1] - b[1]);
                let walls = env.walls_crossed(a, b);
                let st = &mut self.state[pair_index(lo, hi)];
                if sigma > 0.0 {
                    let z: f64 = StandardNormal.sample(&mut self.rng);
                    st.shadow_db = if st.seen {
                        rho * st.shadow_db + innovation * sigma * z
                    } else {
                        sigma * z
                    };
                }
                let rssi_dbm = link_budget(&self.config, distance_m, walls) + st.shadow_db;
                st.up = if st.seen && st.up {
                    rssi_dbm >= down_dbm
                } else {
                    rssi_dbm >= up_dbm
                };
                st.seen = true;
                self.table.links.push(quality(
                    &self.config,
                    &self.table_desc,
                    distance_m,
                    walls,
                    rssi_dbm,
                    st.up,
                ));
            }
        }
        Ok(&self.table)
    }
}
