//! The Zenoh access-control rules of the secure mesh (`access_control` in zenoh 1.x),
//! generated from `[mesh.access]`. Every node gets the same rules; each node applies them
//! to its neighbours, identified by the common name of the certificate they presented
//! (`cert_common_names`). Key patterns come from `meshslam_wire::keys::acl`.
//!
//! Default: deny. A neighbour whose name is not listed gets nothing and can send nothing.
//! A revoked identity (`[mesh.access] revoked`) is left out of every subject, so it is
//! treated as not listed.
//!
//! | subject | may send us (ingress) | we send it (egress) |
//! |---------|------------------------|---------------------|
//! | every listed node (`members`) | subscriptions, queries, queryables, replies, liveliness subscriptions and queries, on `meshslam/**` | everything on `meshslam/**` |
//! | `robot-<i>` | puts/deletes on `robot/<i>/**`, `ooi/<i>/*`, `link/robot-<i>/*`, `map/global/**`, `map/constraints`, `repl/<i>/index`, `repl/*/request`; its own liveliness token; **never** on `robot/*/cmd` (unless a router) | |
//! | `console-<name>` | puts/deletes on `robot/*/cmd`, `mark/*` and `map/decision`; console liveliness tokens | |
//! | routers (`relay-<i>`, and robots listed in `router_robots`) | everything on `meshslam/**` (they forward others' traffic) | |
//!
//! Zenoh's semantics: every configured subject naming the same common name becomes one
//! subject, and within it a deny rule beats an allow rule. So each robot's subject carries
//! the command deny, except a robot listed in `router_robots`: it forwards the console's
//! commands (it is trusted like a relay).
//! What this cannot stop: a router (a relay, or a relay-carrying robot) can forge anything
//! it forwards; routers are trusted infrastructure (docs/security.md).

use meshslam_wire::keys::acl;
use meshslam_wire::{NodeId, RobotId, Role};
use serde_json::{Value, json};

use super::tls::AccessConfig;
use crate::pki::console_common_name;

const ALL_MESSAGES: [&str; 9] = [
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "liveliness_token",
    "declare_liveliness_subscriber",
    "liveliness_query",
];

/// What any member may send: interest in data, never data itself (puts and liveliness
/// tokens are granted per identity).
const READ_MESSAGES: [&str; 6] = [
    "declare_subscriber",
    "query",
    "declare_queryable",
    "reply",
    "declare_liveliness_subscriber",
    "liveliness_query",
];

fn rule(id: &str, flow: &str, permission: &str, messages: &[&str], keys: &[String]) -> Value {
    json!({
        "id": id,
        "permission": permission,
        "flows": [flow],
        "messages": messages,
        "key_exprs": keys,
    })
}

fn put_rule(id: &str, permission: &str, keys: &[String]) -> Value {
    rule(id, "ingress", permission, &["put", "delete"], keys)
}

/// Whether `name` (a certificate common name) is revoked.
fn revoked(access: &AccessConfig, name: &str) -> bool {
    access.revoked.iter().any(|r| r == name)
}

/// The common names of the routers: every relay, plus the relay-carrying robots; none
/// revoked.
pub fn router_names(access: &AccessConfig) -> Vec<String> {
    let mut names: Vec<String> = (1..=access.relays)
        .map(|i| NodeId::Relay(i).to_string())
        .collect();
    names.extend(
        access
            .router_robots
            .iter()
            .map(|&r| NodeId::Robot(RobotId(r)).to_string()),
    );
    names.retain(|n| !revoked(access, n));
    names
}

/// The `access_control` object for a node's Zenoh configuration.
pub fn access_control(access: &AccessConfig) -> Value {
    let robots: Vec<u16> = (1..=access.robots)
        .filter(|&r| !revoked(access, &NodeId::Robot(RobotId(r)).to_string()))
        .collect();
    let consoles: Vec<String> = access
        .consoles
        .iter()
        .map(|n| console_common_name(n))
        .filter(|n| !revoked(access, n))
        .collect();
    let routers = router_names(access);

    let mut members: Vec<String> = robots
        .iter()
        .map(|&r| NodeId::Robot(RobotId(r)).to_string())
        .collect();
    members.extend(routers.iter().cloned());
    members.extend(consoles.iter().cloned());
    members.sort();
    members.dedup();

    let mut rules = vec![
        rule(
            "members-receive",
            "egress",
            "allow",
            &ALL_MESSAGES,
            &[acl::everything()],
        ),
        rule(
            "members-read",
            "ingress",
            "allow",
            &READ_MESSAGES,
            &[acl::everything()],
        ),
        put_rule("robots-never-command", "deny", &[acl::commands()]),
        rule(
            "routers-forward",
            "ingress",
            "allow",
            &ALL_MESSAGES,
            &[acl::everything()],
        ),
    ];
    let mut subjects = vec![
        json!({"id": "members", "cert_common_names": members}),
        json!({"id": "routers", "cert_common_names": routers}),
    ];
    let mut policies = vec![
        json!({"id": "members", "rules": ["members-receive", "members-read"], "subjects": ["members"]}),
        json!({"id": "routers", "rules": ["routers-forward"], "subjects": ["routers"]}),
    ];
    for &r in &robots {
        let id = RobotId(r);
        let node = NodeId::Robot(id);
        let name = node.to_string();
        rules.push(put_rule(
            &format!("{name}-publish"),
            "allow",
            &[
                acl::robot_streams(id),
                acl::objects_of(id),
                acl::links_from(node),
                acl::global_map(),
                acl::constraint_lists(),
                acl::frontier_assignments(),
                acl::submap_index_of(id),
                acl::submap_requests(),
            ],
        ));
        rules.push(rule(
            &format!("{name}-alive"),
            "ingress",
            "allow",
            &["liveliness_token"],
            &[acl::alive(node)],
        ));
        subjects.push(json!({"id": name, "cert_common_names": [name]}));
        let mut own_rules = vec![format!("{name}-publish"), format!("{name}-alive")];
        // A relay-carrying robot forwards the console's commands: no command deny for it
        // (Zenoh merges every subject naming the same common name into one, where a deny
        // would beat the routers' allow).
        if !access.router_robots.contains(&r) {
            own_rules.push("robots-never-command".to_owned());
        }
        policies.push(json!({"id": name, "rules": own_rules, "subjects": [name]}));
    }
    if !consoles.is_empty() {
        rules.push(put_rule(
            "consoles-command",
            "allow",
            &[
                acl::commands(),
                acl::map_marks(),
                acl::constraint_decisions(),
            ],
        ));
        rules.push(rule(
            "consoles-alive",
            "ingress",
            "allow",
            &["liveliness_token"],
            &[acl::alive_role(Role::Console)],
        ));
        subjects.push(json!({"id": "consoles", "cert_common_names": consoles}));
        policies.push(json!({
            "id": "consoles",
            "rules": ["consoles-command", "consoles-alive"],
            "subjects": ["consoles"],
        }));
    }
    json!({
        "enabled": true,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every common name any subject of `acl` lists.
    fn named(acl: &Value) -> Vec<String> {
        acl["subjects"]
            .as_array()
            .unwrap()
            .iter()
            .flat_map(|s| s["cert_common_names"].as_array().unwrap().clone())
            .map(|n| n.as_str().unwrap().to_owned())
            .collect()
    }

    #[test]
    fn revoked_identities_are_in_no_subject() {
        let access = AccessConfig {
            robots: 4,
            relays: 2,
            router_robots: vec![3],
            consoles: vec!["ops".into(), "lost-laptop".into()],
            revoked: vec![
                "robot-2".into(),
                "robot-3".into(),
                "relay-1".into(),
                "console-lost-laptop".into(),
            ],
        };
        let acl = access_control(&access);
        let names = named(&acl);
        for gone in &access.revoked {
            assert!(!names.contains(gone), "{gone} still named: {names:?}");
        }
        for kept in ["robot-1", "robot-4", "relay-2", "console-ops"] {
            assert!(names.iter().any(|n| n == kept), "{kept} missing: {names:?}");
        }
        // No policy refers to a subject that is not there.
        let subjects: Vec<&str> = acl["subjects"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| s["id"].as_str().unwrap())
            .collect();
        for p in acl["policies"].as_array().unwrap() {
            for s in p["subjects"].as_array().unwrap() {
                assert!(subjects.contains(&s.as_str().unwrap()), "{p}");
            }
        }
    }

    #[test]
    fn nothing_revoked_names_everyone() {
        let access = AccessConfig {
            robots: 2,
            relays: 1,
            router_robots: vec![],
            consoles: vec!["ops".into()],
            revoked: vec![],
        };
        let names = named(&access_control(&access));
        for n in ["robot-1", "robot-2", "relay-1", "console-ops"] {
            assert!(names.iter().any(|x| x == n), "{n} missing: {names:?}");
        }
    }

    #[test]
    fn a_revoked_entry_must_be_a_node_identity() {
        for bad in [
            "robot",
            "robot-0",
            "simulator",
            "console-",
            "laptop",
            "relay-x",
        ] {
            let access = AccessConfig {
                revoked: vec![bad.into()],
                ..AccessConfig::default()
            };
            let err = access.validate("mesh.access").expect_err(bad).to_string();
            assert!(err.contains("mesh.access.revoked[0]"), "{bad}: {err}");
        }
        let ok = AccessConfig {
            revoked: vec!["robot-7".into(), "relay-2".into(), "console-ops".into()],
            ..AccessConfig::default()
        };
        ok.validate("mesh.access").unwrap();
    }
}
