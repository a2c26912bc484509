#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::path::Path;

use super::*;
use crate::radio::{OpenSpace, RadioConfig, RadioModel};

fn names(list: &[&str]) -> Vec<String> {
    list.iter().map(|s| (*s).to_owned()).collect()
}

fn mission_nodes() -> Vec<String> {
    names(&["robot-1", "robot-2", "robot-3", "relay-1", "console-0"])
}

#[test]
fn example_scenario_loads_and_plays_in_order() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios/cut-partition-heal.toml");
    let sc = Scenario::load(&path, &mission_nodes()).unwrap();
    assert_eq!(sc.name, "cut-partition-heal");
    assert_eq!(sc.events.len(), 9);
    assert!(sc.events.windows(2).all(|w| w[0].at_ns <= w[1].at_ns));
    let mut p = ScenarioPlayer::new(sc);
    assert!(p.advance(29_999_999_999).is_empty());
    let due = p.advance(30_000_000_000);
    assert_eq!(due.len(), 1);
    assert_eq!(due[0].action, Action::Cut { a: 2, b: 3 });
    assert!(p.state().is_cut(3, 2));
    p.advance(90_000_000_000);
    assert!(!p.state().is_cut(2, 3), "healed at 90 s");
    p.advance(120_000_000_000);
    // Partition {robot-2, robot-3}: links across it cut, inside and outside it not.
    assert!(!p.state().is_cut(1, 2) && !p.state().is_cut(0, 3));
    assert!(p.state().is_cut(1, 3) && p.state().is_cut(0, 2) && p.state().is_cut(2, 3));
    p.advance(150_000_000_000);
    assert!(p.state().is_dead(3) && p.state().is_cut(0, 3));
    p.advance(200_000_000_000);
    assert!(!p.state().is_dead(3) && !p.state().is_cut(0, 2));
    assert_eq!(p.state().position_override(3), Some([12.0, 4.5]));
    assert!(!p.finished());
    p.advance(u64::MAX);
    assert!(p.finished());
}

#[test]
fn state_applies_to_links() {
    let mut m = RadioModel::new(RadioConfig::default(), 0).unwrap();
    let positions: Vec<[f64; 2]> = (0..4).map(|i| [f64::from(i) * 5.0, 0.0]).collect();
    let base = m.tick(&OpenSpace, &positions).unwrap().clone();
    let mut st = ScenarioState::new(4);
    st.apply_action(&Action::Cut { a: 0, b: 1 });
    st.apply_action(&Action::Kill { node: 3 });
    st.apply_action(&Action::Loss {
        link: Some((1, 2)),
        loss: 0.5,
    });
    let mut t = base.clone();
    st.apply(&mut t);
    assert!(!t.get(0, 1).unwrap().up);
    assert!(!t.get(3, 0).unwrap().up && !t.get(2, 3).unwrap().up);
    let expect = 1.0 - (1.0 - base.get(1, 2).unwrap().loss) * 0.5;
    assert!((t.get(1, 2).unwrap().loss - expect).abs() < 1e-12);
    assert_eq!(t.get(0, 2), base.get(0, 2));
    st.apply_action(&Action::Loss {
        link: Some((1, 2)),
        loss: 0.0,
    });
    st.apply_action(&Action::Restart { node: 3 });
    st.apply_action(&Action::Heal { link: None });
    let mut t = base.clone();
    st.apply(&mut t);
    assert_eq!(t, base);
}

fn parse_err(text: &str) -> String {
    Scenario::parse("test.toml", text, &mission_nodes())
        .unwrap_err()
        .to_string()
}

#[test]
fn errors_name_line_and_key() {
    let e = parse_err(
        "name = \"x\"\n\n[[event]]\nat_s = 1.0\naction = \"cut\"\na = \"robot-1\"\nb = \"robot-9\"\n",
    );
    assert!(
        e.contains("line 3") && e.contains("robot-9") && e.contains("`b`"),
        "{e}"
    );
    let e = parse_err("name = \"x\"\n[[event]]\nat_s = 1.0\naction = \"explode\"\n");
    assert!(e.contains("explode") && e.contains("line 4"), "{e}");
    let e = parse_err("name = \"x\"\n[[event]]\nat_s = 1.0\naction = \"kill\"\n");
    assert!(e.contains("needs `node`"), "{e}");
    let e = parse_err(
        "name = \"x\"\n[[event]]\nat_s = 1.0\naction = \"kill\"\nnode = \"robot-1\"\nloss = 0.5\n",
    );
    assert!(e.contains("does not use `loss`"), "{e}");
    let e = parse_err("name = \"x\"\n[[event]]\nat_s = -1.0\naction = \"heal\"\n");
    assert!(e.contains("at_s"), "{e}");
    let e = parse_err("name = \"x\"\n[[event]]\nat_s = 1.0\naction = \"loss\"\nloss = 2.0\n");
    assert!(e.contains("0..=1"), "{e}");
    let e = parse_err("name = \"x\"\n[[event]]\nat_s = 1.0\naction = \"heal\"\na = \"robot-1\"\n");
    assert!(e.contains("both `a` and `b`"), "{e}");
    let e = parse_err("name = \"x\"\n[[event]]\nat_s = 1.0\nactoin = \"heal\"\n");
    assert!(e.contains("actoin"), "{e}");
    let e = Scenario::load(Path::new("/nonexistent/s.toml"), &mission_nodes())
        .unwrap_err()
        .to_string();
    assert!(e.contains("/nonexistent/s.toml"), "{e}");
}

#[test]
fn equal_times_keep_file_order() {
    let text = "name = \"x\"\n[[event]]\nat_s = 5.0\naction = \"kill\"\nnode = \"relay-1\"\n[[event]]\nat_s = 1.0\naction = \"cut\"\na = \"robot-1\"\nb = \"robot-2\"\n[[event]]\nat_s = 5.0\naction = \"restart\"\nnode = \"relay-1\"\n";
    let sc = Scenario::parse("t", text, &mission_nodes()).unwrap();
    assert!(matches!(sc.events[0].action, Action::Cut { .. }));
    assert!(matches!(sc.events[1].action, Action::Kill { .. }));
    assert!(matches!(sc.events[2].action, Action::Restart { .. }));
    assert!(sc.events[0].line > sc.events[1].line && sc.events[2].line > sc.events[0].line);
    let mut p = ScenarioPlayer::new(sc);
    p.advance(5_000_000_000);
    assert!(
        !p.state().is_dead(3),
        "kill then restart at the same time: alive"
    );
}
