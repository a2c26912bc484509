//! `report.md`: the mission report for people (the same figures as `report.json`).

use std::fmt::Write as _;

use super::compare::{MissionFigures, NoMeshComparison};
use super::relays::RelaysReport;
use super::report::MissionReport;

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "—".into(), |v| format!("{v:.digits$}"))
}

fn pct(v: f64) -> String {
    format!("{:.1} %", 100.0 * v)
}

/// Renders the report as Markdown.
pub fn render(r: &MissionReport) -> String {
    let mut s = String::new();
    // Writing into a String cannot fail.
    let _ = write_all(&mut s, r);
    s
}

fn write_all(s: &mut String, r: &MissionReport) -> std::fmt::Result {
    writeln!(s, "# Mission on '{}'", r.world)?;
    writeln!(s)?;
    writeln!(
        s,
        "{} robots, seed {}, {:.0} s simulated at a {:.0} ms tick{}.",
        r.robots,
        r.seed,
        r.sim_time_s,
        r.tick_ms,
        r.scenario
            .as_ref()
            .map_or_else(String::new, |n| format!(", scenario '{n}'"))
    )?;
    writeln!(s)?;
    writeln!(
        s,
        "Coverage **{}** of {:.0} m² reachable ({:.0} m² seen); KQ {} m²/m.",
        pct(r.coverage),
        r.reachable_m2,
        r.seen_m2,
        opt(r.kq_m2_per_m, 3)
    )?;
    writeln!(s)?;
    writeln!(s, "## Robots")?;
    writeln!(s)?;
    writeln!(
        s,
        "| robot | driven m | scans | collisions walls / robots | coverage | ATE local m | ATE global m | objects located | autonomy |"
    )?;
    writeln!(s, "|---|---:|---:|---:|---:|---:|---:|---:|---|")?;
    for p in &r.per_robot {
        writeln!(
            s,
            "| {} | {:.1} | {} | {} / {} | {} | {} | {} | {} | {} |",
            p.name,
            p.driven_m,
            p.scans,
            p.collisions,
            p.robot_collisions,
            pct(p.coverage),
            opt(p.ate_local.map(|a| a.start_aligned.rmse_m), 3),
            opt(p.ate_global.map(|a| a.best_fit.rmse_m), 3),
            p.objects_located,
            p.autonomy
        )?;
    }
    writeln!(s)?;
    danger(s, r)?;
    let o = &r.objects;
    writeln!(s, "## Objects of interest")?;
    writeln!(s)?;
    writeln!(
        s,
        "{} true, {} seen by a camera, {} reported to the console, {} after de-duplication; precision {}, recall {:.2}, mean error {} m.",
        o.truth,
        o.seen_by_camera,
        o.reported,
        o.tracks.len(),
        opt(o.precision, 2),
        o.recall,
        opt(o.mean_error_m, 3)
    )?;
    writeln!(s)?;
    writeln!(s, "## Mesh traffic")?;
    writeln!(s)?;
    writeln!(
        s,
        "| class | published | pub. bytes | delivered | deliv. bytes | unreachable | lost | overflow |"
    )?;
    writeln!(s, "|---|---:|---:|---:|---:|---:|---:|---:|")?;
    for (class, t) in &r.traffic {
        writeln!(
            s,
            "| {class} | {} | {} | {} | {} | {} | {} | {} |",
            t.published,
            t.published_bytes,
            t.delivered,
            t.delivered_bytes,
            t.unreachable,
            t.lost,
            t.overflow
        )?;
    }
    writeln!(s)?;
    writeln!(
        s,
        "{} partition change(s); {} event(s).",
        r.partitions.len().saturating_sub(1),
        r.events.len()
    )?;
    writeln!(s)?;
    relays(s, &r.relays)?;
    if let Some(c) = &r.compare_no_mesh {
        comparison(s, c)?;
    }
    if !r.events.is_empty() {
        writeln!(s, "## Events")?;
        writeln!(s)?;
        for (t, e) in &r.events {
            writeln!(s, "- {t:.2} s: {e}")?;
        }
        writeln!(s)?;
    }
    Ok(())
}

fn danger(s: &mut String, r: &MissionReport) -> std::fmt::Result {
    let d = &r.danger;
    writeln!(s, "## Danger zones")?;
    writeln!(s)?;
    writeln!(
        s,
        "{} zone(s) on the site; the console marked them with {} disc(s) ({} mark messages). Ground truth: robots' footprints over a zone {:.1} s in all, {} entries.",
        d.zones, d.marks, d.mark_messages, d.inside_s, d.entries
    )?;
    writeln!(s)?;
    writeln!(
        s,
        "| robot | time inside s | entries | marks applied | marks pending (global) |"
    )?;
    writeln!(s, "|---|---:|---:|---:|---:|")?;
    for p in &r.per_robot {
        writeln!(
            s,
            "| {} | {:.1} | {} | {} | {} |",
            p.name,
            p.danger_inside_s,
            p.danger_entries,
            p.danger_marks_applied,
            p.danger_marks_pending
        )?;
    }
    writeln!(s)?;
    Ok(())
}

fn relays(s: &mut String, r: &RelaysReport) -> std::fmt::Result {
    writeln!(s, "## Relays")?;
    writeln!(s)?;
    let standing: Vec<String> = r
        .standing_m
        .iter()
        .map(|p| format!("({:.1}, {:.1})", p[0], p[1]))
        .collect();
    writeln!(
        s,
        "Standing: {}. {} carries {} relay(s) and dropped {}.",
        if standing.is_empty() {
            "none".to_owned()
        } else {
            standing.join(", ")
        },
        r.carrier.as_deref().unwrap_or("no robot"),
        r.carried,
        r.drops.len()
    )?;
    writeln!(s)?;
    if !r.drops.is_empty() {
        writeln!(
            s,
            "| dropped | by | at s | position m | predicted link dBm |"
        )?;
        writeln!(s, "|---|---|---:|---|---:|")?;
        for d in &r.drops {
            writeln!(
                s,
                "| {} | {} | {:.2} | ({:.2}, {:.2}) | {:.1} |",
                d.name, d.by, d.at_s, d.position_m[0], d.position_m[1], d.predicted_rssi_dbm
            )?;
        }
        writeln!(s)?;
    }
    if !r.forwarded.is_empty() {
        let f: Vec<String> = r
            .forwarded
            .iter()
            .map(|(n, c)| format!("{n} {c}"))
            .collect();
        writeln!(s, "Deliveries forwarded as a hop: {}.", f.join(", "))?;
        writeln!(s)?;
    }
    if let Some(p) = &r.plan {
        writeln!(
            s,
            "### Proposed relay positions keeping the explored area connected"
        )?;
        writeln!(s)?;
        writeln!(
            s,
            "Greedy maximum coverage (`plan_relays`) on the explored map, base at the console, a link usable at ≥ {:.0} dBm predicted; {} samples of the explored free area every {:.1} m.",
            p.min_rssi_dbm, p.samples, p.sample_spacing_m
        )?;
        writeln!(s)?;
        if p.proposed_m.is_empty() {
            writeln!(s, "No position adds coverage.")?;
        } else {
            writeln!(s, "| proposed | position m | links to |")?;
            writeln!(s, "|---|---|---|")?;
            for (k, (q, u)) in p.proposed_m.iter().zip(&p.uplinks).enumerate() {
                writeln!(
                    s,
                    "| proposed-{} | ({:.1}, {:.1}) | {u} |",
                    k + 1,
                    q[0],
                    q[1]
                )?;
            }
        }
        writeln!(s)?;
        writeln!(s, "| explored area with a link to the console | share |")?;
        writeln!(s, "|---|---:|")?;
        writeln!(s, "| standing relays only | {} |", pct(p.covered_standing))?;
        writeln!(
            s,
            "| with the relays dropped | {} |",
            pct(p.covered_with_drops)
        )?;
        writeln!(
            s,
            "| with the proposed relays | {} |",
            pct(p.covered_with_proposed)
        )?;
        writeln!(s)?;
    }
    Ok(())
}

fn comparison(s: &mut String, c: &NoMeshComparison) -> std::fmt::Result {
    writeln!(s, "## With and without the mesh")?;
    writeln!(s)?;
    writeln!(
        s,
        "The same mission (seed, site, robots) with every mesh link cut: the robots map alone."
    )?;
    writeln!(s)?;
    writeln!(s, "| | mesh | no mesh |")?;
    writeln!(s, "|---|---:|---:|")?;
    let (a, b) = (&c.mesh, &c.no_mesh);
    let row = |s: &mut String, name: &str, f: &dyn Fn(&MissionFigures) -> String| {
        writeln!(s, "| {name} | {} | {} |", f(a), f(b))
    };
    row(s, "coverage", &|f| pct(f.coverage))?;
    row(s, "seen m²", &|f| format!("{:.0}", f.seen_m2))?;
    row(s, "KQ m²/m", &|f| opt(f.kq_m2_per_m, 3))?;
    row(s, "objects found at the console", &|f| {
        format!("{} of {}", f.objects_found, f.objects_truth)
    })?;
    row(s, "recall", &|f| format!("{:.2}", f.objects_recall))?;
    row(s, "messages delivered", &|f| {
        f.delivered_messages.to_string()
    })?;
    for (i, p) in a.per_robot.iter().enumerate() {
        let robot = |f: &MissionFigures| f.per_robot.get(i).cloned();
        row(s, &format!("{} ATE local m", p.name), &|f| {
            opt(robot(f).and_then(|r| r.ate_local_m), 3)
        })?;
        row(s, &format!("{} ATE global m", p.name), &|f| {
            opt(robot(f).and_then(|r| r.ate_global_m), 3)
        })?;
        row(s, &format!("{} coverage", p.name), &|f| {
            robot(f).map_or_else(|| "—".into(), |r| pct(r.coverage))
        })?;
        row(s, &format!("{} objects located on board", p.name), &|f| {
            robot(f).map_or_else(|| "—".into(), |r| r.objects_located.to_string())
        })?;
    }
    writeln!(s)?;
    Ok(())
}
