//! Applying a scenario's events in time order, and their effect on the radio's links.

use std::collections::{BTreeMap, BTreeSet};

use super::{Action, Event, Scenario};
use crate::radio::LinkTable;

fn key(a: usize, b: usize) -> (usize, usize) {
    (a.min(b), a.max(b))
}

/// What the events so far have done: cut links, dead nodes, moved nodes, extra loss.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ScenarioState {
    node_count: usize,
    cut: BTreeSet<(usize, usize)>,
    dead: BTreeSet<usize>,
    moved_m: BTreeMap<usize, [f64; 2]>,
    link_loss: BTreeMap<(usize, usize), f64>,
    all_loss: f64,
}

impl ScenarioState {
    pub fn new(node_count: usize) -> Self {
        Self {
            node_count,
            ..Self::default()
        }
    }

    pub fn apply_action(&mut self, action: &Action) {
        match action {
            Action::Cut { a, b } => {
                self.cut.insert(key(*a, *b));
            }
            Action::Heal { link: Some((a, b)) } => {
                self.cut.remove(&key(*a, *b));
            }
            Action::Heal { link: None } => self.cut.clear(),
            Action::Partition { nodes } => {
                for &inside in nodes {
                    for other in (0..self.node_count).filter(|o| !nodes.contains(o)) {
                        self.cut.insert(key(inside, other));
                    }
                }
            }
            Action::Kill { node } => {
                self.dead.insert(*node);
            }
            Action::Restart { node } => {
                self.dead.remove(node);
            }
            Action::Move { node, to_m } => {
                self.moved_m.insert(*node, *to_m);
            }
            Action::Loss {
                link: Some((a, b)),
                loss,
            } => {
                if *loss > 0.0 {
                    self.link_loss.insert(key(*a, *b), *loss);
                } else {
                    self.link_loss.remove(&key(*a, *b));
                }
            }
            Action::Loss { link: None, loss } => self.all_loss = *loss,
        }
    }

    pub fn is_dead(&self, node: usize) -> bool {
        self.dead.contains(&node)
    }

    pub fn is_cut(&self, a: usize, b: usize) -> bool {
        self.cut.contains(&key(a, b)) || self.is_dead(a) || self.is_dead(b)
    }

    /// Where a moved node now is (the mission places it there before the radio tick).
    pub fn position_override(&self, node: usize) -> Option<[f64; 2]> {
        self.moved_m.get(&node).copied()
    }

    /// Imposes the cuts, dead nodes and extra loss on a tick's links. Extra loss combines
    /// with the radio's: delivered = (1 - radio loss) * (1 - extra loss).
    pub fn apply(&self, links: &mut LinkTable) {
        let n = links.node_count();
        for &(a, b) in &self.cut {
            if let Some(l) = links.get_mut(a, b) {
                *l = l.cut();
            }
        }
        for &d in &self.dead {
            if d < n {
                links.cut_node(d);
            }
        }
        for a in 0..n {
            for b in a + 1..n {
                let extra = self.link_loss.get(&(a, b)).copied().unwrap_or(0.0);
                let keep = (1.0 - extra) * (1.0 - self.all_loss);
                if keep < 1.0
                    && let Some(l) = links.get_mut(a, b)
                    && l.up
                {
                    l.loss = 1.0 - (1.0 - l.loss) * keep;
                }
            }
        }
    }
}

/// Plays a scenario against simulated time.
#[derive(Debug, Clone)]
pub struct ScenarioPlayer {
    scenario: Scenario,
    next: usize,
    state: ScenarioState,
}

impl ScenarioPlayer {
    pub fn new(scenario: Scenario) -> Self {
        let state = ScenarioState::new(scenario.nodes.len());
        Self {
            scenario,
            next: 0,
            state,
        }
    }

    /// Applies every event due at or before `now_ns` (in order) and returns them, so the
    /// mission can act on kills, restarts and moves.
    pub fn advance(&mut self, now_ns: u64) -> &[Event] {
        let start = self.next;
        while let Some(ev) = self.scenario.events.get(self.next) {
            if ev.at_ns > now_ns {
                break;
            }
            tracing::debug!(line = ev.line, ?ev.action, "scenario event");
            self.state.apply_action(&ev.action);
            self.next += 1;
        }
        &self.scenario.events[start..self.next]
    }

    pub fn state(&self) -> &ScenarioState {
        &self.state
    }

    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    pub fn finished(&self) -> bool {
        self.next >= self.scenario.events.len()
    }
}
