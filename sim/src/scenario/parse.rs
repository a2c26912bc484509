//! The TOML format of a scenario and its validation against the mission's nodes.
//!
//! ```toml
//! name = "cut-and-heal"
//! [[event]]
//! at_s = 30.0
//! action = "cut"        # cut | heal | partition | kill | restart | move | loss
//! a = "robot-1"
//! b = "relay-1"
//! ```

use std::path::Path;

use serde::Deserialize;
use toml::Spanned;

use super::ScenarioError;

/// The kinds of event, as written in `action = "..."`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
enum Kind {
    Cut,
    Heal,
    Partition,
    Kill,
    Restart,
    Move,
    Loss,
}

/// One `[[event]]` table as written (every key the kinds use; which are needed depends
/// on `action`).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawEvent {
    at_s: f64,
    action: Kind,
    a: Option<String>,
    b: Option<String>,
    node: Option<String>,
    nodes: Option<Vec<String>>,
    to_m: Option<[f64; 2]>,
    loss: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawScenario {
    name: String,
    #[serde(default)]
    description: String,
    #[serde(default)]
    event: Vec<Spanned<RawEvent>>,
}

/// A validated action; nodes are indices into the mission's node list.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// Cut the link between two nodes (both directions) until healed.
    Cut { a: usize, b: usize },
    /// Heal one link (`Some`), or every cut and partition (`None`).
    Heal { link: Option<(usize, usize)> },
    /// Cut every link between these nodes and the others.
    Partition { nodes: Vec<usize> },
    /// Switch a node off: all its links down; the mission stops its process.
    Kill { node: usize },
    /// Switch a killed node back on; the mission restarts its process.
    Restart { node: usize },
    /// Put a node (a relay) at a new position, metres in the world frame.
    Move { node: usize, to_m: [f64; 2] },
    /// Extra loss on one link (`Some`) or on every link (`None`); 0 removes it.
    Loss {
        link: Option<(usize, usize)>,
        loss: f64,
    },
}

/// An action at a time since the mission start.
#[derive(Debug, Clone, PartialEq)]
pub struct Event {
    pub at_ns: u64,
    pub action: Action,
    /// Where it was written (1-based line), for logs.
    pub line: usize,
}

/// A validated scenario: events sorted by time (file order among equal times).
#[derive(Debug, Clone, PartialEq)]
pub struct Scenario {
    pub name: String,
    pub description: String,
    /// The node names the events were resolved against (index = node).
    pub nodes: Vec<String>,
    pub events: Vec<Event>,
}

impl Scenario {
    /// Reads and validates a scenario file against the mission's node names.
    pub fn load(path: &Path, nodes: &[String]) -> Result<Self, ScenarioError> {
        let file = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Read {
            file: file.clone(),
            source,
        })?;
        Self::parse(&file, &text, nodes)
    }

    /// Parses and validates scenario text (`file` only names it in errors).
    pub fn parse(file: &str, text: &str, nodes: &[String]) -> Result<Self, ScenarioError> {
        let raw: RawScenario = toml::from_str(text).map_err(|e| ScenarioError::Parse {
            file: file.to_owned(),
            message: e.to_string(),
        })?;
        let mut events = Vec::with_capacity(raw.event.len());
        for (i, spanned) in raw.event.iter().enumerate() {
            let line = line_of(text, spanned.span().start);
            let err = |message: String| ScenarioError::Event {
                file: file.to_owned(),
                line,
                index: i + 1,
                message,
            };
            let ev = spanned.get_ref();
            if !(ev.at_s.is_finite() && ev.at_s >= 0.0) {
                return Err(err(format!("`at_s` = {} must be >= 0", ev.at_s)));
            }
            let action = resolve(ev, nodes).map_err(err)?;
            events.push(Event {
                at_ns: (ev.at_s * 1e9).round() as u64,
                action,
                line,
            });
        }
        // Stable: equal times keep the file's order.
        events.sort_by_key(|e| e.at_ns);
        Ok(Self {
            name: raw.name,
            description: raw.description,
            nodes: nodes.to_vec(),
            events,
        })
    }
}

fn line_of(text: &str, offset: usize) -> usize {
    text.as_bytes()[..offset.min(text.len())]
        .iter()
        .filter(|b| **b == b'\n')
        .count()
        + 1
}

fn node_index(nodes: &[String], key: &str, name: &str) -> Result<usize, String> {
    nodes.iter().position(|n| n == name).ok_or_else(|| {
        format!(
            "`{key}` = \"{name}\" is not a node of this mission (nodes: {})",
            nodes.join(", ")
        )
    })
}

fn required<'a, T>(v: &'a Option<T>, key: &str, kind: Kind) -> Result<&'a T, String> {
    v.as_ref()
        .ok_or_else(|| format!("action {kind:?} needs `{key}`"))
}

/// Allowed keys per kind, to reject keys that would be silently ignored.
fn check_unused(ev: &RawEvent, allowed: &[&str]) -> Result<(), String> {
    let present = [
        ("a", ev.a.is_some()),
        ("b", ev.b.is_some()),
        ("node", ev.node.is_some()),
        ("nodes", ev.nodes.is_some()),
        ("to_m", ev.to_m.is_some()),
        ("loss", ev.loss.is_some()),
    ];
    match present.iter().find(|(k, set)| *set && !allowed.contains(k)) {
        Some((k, _)) => Err(format!("action {:?} does not use `{k}`", ev.action)),
        None => Ok(()),
    }
}

/// An optional link given by `a` and `b` (both or neither).
fn optional_link(ev: &RawEvent, nodes: &[String]) -> Result<Option<(usize, usize)>, String> {
    match (&ev.a, &ev.b) {
        (None, None) => Ok(None),
        (Some(a), Some(b)) => {
            let (a, b) = (node_index(nodes, "a", a)?, node_index(nodes, "b", b)?);
            if a == b {
                return Err("`a` and `b` are the same node".to_owned());
            }
            Ok(Some((a, b)))
        }
        _ => Err("give both `a` and `b`, or neither".to_owned()),
    }
}

fn resolve(ev: &RawEvent, nodes: &[String]) -> Result<Action, String> {
    let k = ev.action;
    Ok(match k {
        Kind::Cut => {
            check_unused(ev, &["a", "b"])?;
            let (a, b) = optional_link(ev, nodes)?.ok_or("action Cut needs `a` and `b`")?;
            Action::Cut { a, b }
        }
        Kind::Heal => {
            check_unused(ev, &["a", "b"])?;
            Action::Heal {
                link: optional_link(ev, nodes)?,
            }
        }
        Kind::Partition => {
            check_unused(ev, &["nodes"])?;
            let names = required(&ev.nodes, "nodes", k)?;
            if names.is_empty() {
                return Err("`nodes` is empty".to_owned());
            }
            let mut idx = names
                .iter()
                .map(|n| node_index(nodes, "nodes", n))
                .collect::<Result<Vec<_>, _>>()?;
            idx.sort_unstable();
            idx.dedup();
            Action::Partition { nodes: idx }
        }
        Kind::Kill | Kind::Restart => {
            check_unused(ev, &["node"])?;
            let node = node_index(nodes, "node", required(&ev.node, "node", k)?)?;
            if k == Kind::Kill {
                Action::Kill { node }
            } else {
                Action::Restart { node }
            }
        }
        Kind::Move => {
            check_unused(ev, &["node", "to_m"])?;
            let node = node_index(nodes, "node", required(&ev.node, "node", k)?)?;
            let to_m = *required(&ev.to_m, "to_m", k)?;
            if !(to_m[0].is_finite() && to_m[1].is_finite()) {
                return Err("`to_m` must be finite".to_owned());
            }
            Action::Move { node, to_m }
        }
        Kind::Loss => {
            check_unused(ev, &["a", "b", "loss"])?;
            let loss = *required(&ev.loss, "loss", k)?;
            if !(0.0..=1.0).contains(&loss) {
                return Err(format!("`loss` = {loss} must be in 0..=1"));
            }
            Action::Loss {
                link: optional_link(ev, nodes)?,
                loss,
            }
        }
    })
}
