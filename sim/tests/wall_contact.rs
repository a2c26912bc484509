//! Where and why robots touch walls in the default mission: a probe (ignored; run by hand
//! with `-- --ignored --nocapture wall_contact::probe`, seeds from `CONTACT_SEEDS`).

use meshslam_agent::node::autonomy::AutonomyOptions;
use meshslam_sim::mission::engine::Engine;
use meshslam_sim::mission::{MissionArgs, engine_config, load_world};
use meshslam_sim::world::World;
use meshslam_slam::Pose2;
use meshslam_slam::explore::{ClassifyOptions, Costmap, NavGrid};

/// Distance from a point to the nearest non-traversable cell's square of the world (m),
/// searched within `max_m`.
fn wall_distance_m(world: &World, x_m: f64, y_m: f64, max_m: f64) -> f64 {
    let (ix0, iy0) = world.cell_of(x_m - max_m, y_m - max_m);
    let (ix1, iy1) = world.cell_of(x_m + max_m, y_m + max_m);
    let r = world.resolution_m();
    let [ox, oy] = world.origin_m();
    let mut best = max_m;
    for iy in iy0..=iy1 {
        for ix in ix0..=ix1 {
            if world.cell(ix, iy).is_traversable() {
                continue;
            }
            let cx0 = ox + ix as f64 * r;
            let cy0 = oy + iy as f64 * r;
            let dx = x_m - x_m.clamp(cx0, cx0 + r);
            let dy = y_m - y_m.clamp(cy0, cy0 + r);
            best = best.min(dx.hypot(dy));
        }
    }
    best
}

/// Points along a polyline every `step_m`.
fn sample(path: &[(f64, f64)], step_m: f64) -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    for w in path.windows(2) {
        let (a, b) = (w[0], w[1]);
        let len = (b.0 - a.0).hypot(b.1 - a.1);
        let n = (len / step_m).ceil().max(1.0) as usize;
        for k in 0..n {
            let t = k as f64 / n as f64;
            out.push((a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1)));
        }
    }
    if let Some(&l) = path.last() {
        out.push(l);
    }
    out
}

fn dist_to_polyline(p: (f64, f64), path: &[(f64, f64)]) -> f64 {
    if path.len() == 1 {
        return (p.0 - path[0].0).hypot(p.1 - path[0].1);
    }
    path.windows(2)
        .map(|w| {
            let (a, b) = (w[0], w[1]);
            let (ex, ey) = (b.0 - a.0, b.1 - a.1);
            let l2 = ex * ex + ey * ey;
            let t = if l2 > 0.0 {
                (((p.0 - a.0) * ex + (p.1 - a.1) * ey) / l2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            (p.0 - a.0 - t * ex).hypot(p.1 - a.1 - t * ey)
        })
        .fold(f64::INFINITY, f64::min)
}

#[test]
#[ignore = "a probe: run by hand"]
fn probe() {
    let seeds: Vec<u64> = std::env::var("CONTACT_SEEDS")
        .unwrap_or_else(|_| "3".into())
        .split(',')
        .map(|s| s.trim().parse().unwrap())
        .collect();
    let duration_s: f64 = std::env::var("CONTACT_DURATION_S")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(150.0);
    for seed in seeds {
        let args = MissionArgs {
            seed,
            duration_s,
            quiet: true,
            ..MissionArgs::default()
        };
        let config = engine_config(&args).unwrap();
        let site = load_world(&args.world).unwrap();
        let mut engine = Engine::new(config, site).unwrap();
        let n = engine.robots.len();
        let mut last: Vec<u64> = vec![0; n];
        let mut episode: Vec<Option<(f64, u64)>> = vec![None; n];
        while !engine.finished() {
            // What each robot had planned before this tick's motion.
            let before: Vec<_> = engine
                .robots
                .iter()
                .map(|r| {
                    let node = r.node.as_ref().unwrap();
                    let a = node.autonomy();
                    (
                        a.state(),
                        a.path_m().map(<[(f64, f64)]>::to_vec),
                        node.mapping().local_from_robot(),
                        r.drive.pose(),
                    )
                })
                .collect();
            engine.step().unwrap();
            let t = engine.now_ns() as f64 * 1e-9;
            for i in 0..n {
                let r = &engine.robots[i];
                let c = r.drive.collisions();
                let hit = c > last[i];
                last[i] = c;
                if !hit {
                    if let Some((t0, k)) = episode[i].take() {
                        eprintln!(
                            "  seed {seed} r{} episode {t0:.2}-{t:.2} s: {k} ticks",
                            i + 1
                        );
                    }
                    continue;
                }
                let new = episode[i].is_none();
                let e = episode[i].get_or_insert((t, 0));
                e.1 += 1;
                if !new {
                    continue;
                }
                let (state, path, est_local, truth_before) = &before[i];
                // The local map placed in the world where it lies around the robot now:
                // through the estimate and the truth of this tick (the SLAM drift so far
                // is in the map and the estimate alike).
                let start: Pose2 = truth_before.compose(&est_local.inverse());
                let est = start.compose(est_local);
                let err_start = {
                    let e = r.start.compose(est_local);
                    (e.x_m - truth_before.x_m).hypot(e.y_m - truth_before.y_m)
                };
                let truth = r.drive.pose();
                let world = &engine.site.world;
                let err = err_start;
                let wall = wall_distance_m(world, truth.x_m, truth.y_m, 1.0);
                let (path_w, track, path_min, own_min) = match path {
                    Some(p) => {
                        let pw: Vec<(f64, f64)> = p
                            .iter()
                            .map(|&(x, y)| start.transform_point(x, y))
                            .collect();
                        // The path near the robot: within 1.5 m of its estimate.
                        let near: Vec<(f64, f64)> = sample(&pw, 0.05)
                            .into_iter()
                            .filter(|q| (q.0 - est.x_m).hypot(q.1 - est.y_m) < 1.5)
                            .collect();
                        let min_world = near
                            .iter()
                            .map(|q| wall_distance_m(world, q.0, q.1, 1.0))
                            .fold(f64::INFINITY, f64::min);
                        // The clearance the robot's own costmap gives the path near it.
                        let grid = r
                            .node
                            .as_ref()
                            .unwrap()
                            .mapping()
                            .render(AutonomyOptions::default().map_resolution_m);
                        let own = NavGrid::from_occupancy(&grid, &ClassifyOptions::default())
                            .and_then(|nav| Costmap::new(nav, &AutonomyOptions::default().costmap))
                            .map(|cm| {
                                sample(p, 0.05)
                                    .into_iter()
                                    .filter(|q| {
                                        (q.0 - est_local.x_m).hypot(q.1 - est_local.y_m) < 1.5
                                    })
                                    .filter_map(|q| cm.clearance_m(cm.nav().cell_of(q.0, q.1)))
                                    .fold(f64::INFINITY, f64::min)
                            })
                            .unwrap_or(f64::NAN);
                        (
                            pw.len(),
                            dist_to_polyline((truth.x_m, truth.y_m), &pw),
                            min_world,
                            own,
                        )
                    }
                    None => (0, f64::NAN, f64::NAN, f64::NAN),
                };
                eprintln!(
                    "seed {seed} r{} t {t:.2} truth ({:.2}, {:.2}, {:.0}°) wall {wall:.3} \
                     slam err {err:.3} state {state:?} path pts {path_w} track {track:.3} \
                     path-near world clear {path_min:.3} own-map clear (centres) {own_min:.3}",
                    i + 1,
                    truth.x_m,
                    truth.y_m,
                    truth.theta_rad.to_degrees(),
                );
            }
        }
        let ticks: Vec<u64> = engine.robots.iter().map(|r| r.drive.collisions()).collect();
        eprintln!("seed {seed}: wall contact ticks {ticks:?}");
    }
}
