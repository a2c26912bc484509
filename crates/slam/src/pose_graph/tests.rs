use super::*;
use crate::pose::normalize_angle;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn constraint(
    from: VertexId,
    to: VertexId,
    z: Pose2,
    info: Mat3,
    kind: ConstraintKind,
    kernel: RobustKernel,
) -> Constraint {
    Constraint {
        from,
        to,
        from_from_to: z,
        information: info,
        kernel,
        kind,
        active: true,
    }
}

/// A square of `4 * per_side` steps of 1 m, with a loop closure from the last pose back
/// to the first. Returns `(graph, ground truth, loop closure id)`.
fn noisy_square(
    per_side: usize,
    seed: u64,
    loop_measurement: Option<Pose2>,
) -> (PoseGraph, Vec<Pose2>, Option<ConstraintId>) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut truth = vec![Pose2::IDENTITY];
    for side in 0..4 {
        for step in 0..per_side {
            let turn = if step + 1 == per_side && side < 3 {
                std::f64::consts::FRAC_PI_2
            } else {
                0.0
            };
            let last = *truth.last().unwrap_or(&Pose2::IDENTITY);
            truth.push(last * Pose2::new(1.0, 0.0, turn));
        }
    }
    let mut graph = PoseGraph::new();
    let odo_info = diagonal_information(100.0, 400.0);
    let mut estimate = Pose2::IDENTITY;
    let mut ids = vec![graph.add_vertex(estimate, true)];
    for k in 1..truth.len() {
        let z_true = truth[k - 1].between(&truth[k]);
        let z = Pose2::new(
            z_true.x_m + rng.random_range(-0.05..0.05),
            z_true.y_m + rng.random_range(-0.05..0.05),
            z_true.theta_rad + rng.random_range(-0.04..0.04),
        );
        estimate = estimate * z;
        ids.push(graph.add_vertex(estimate, false));
        graph
            .add_constraint(constraint(
                ids[k - 1],
                ids[k],
                z,
                odo_info,
                ConstraintKind::Consecutive,
                RobustKernel::None,
            ))
            .unwrap();
    }
    let last = ids.len() - 1;
    let lc = loop_measurement.map(|z| {
        graph
            .add_constraint(constraint(
                ids[last],
                ids[0],
                z,
                diagonal_information(1000.0, 4000.0),
                ConstraintKind::LoopClosure,
                RobustKernel::Cauchy { c: 3.0 },
            ))
            .unwrap()
    });
    (graph, truth, lc)
}

fn mean_error(graph: &PoseGraph, truth: &[Pose2]) -> f64 {
    truth
        .iter()
        .enumerate()
        .map(|(i, t)| {
            let p = graph.pose(VertexId(i as u32)).unwrap();
            (p.x_m - t.x_m).hypot(p.y_m - t.y_m)
        })
        .sum::<f64>()
        / truth.len() as f64
}

#[test]
fn synthetic_square_loop_closes() {
    let (mut truth_graph, truth, _) = noisy_square(10, 1, None);
    let drift_before = mean_error(&truth_graph, &truth);
    let end_before = truth_graph.pose(VertexId(40)).unwrap().translation_norm_m();
    let z = truth.last().unwrap().between(&truth[0]);
    let (mut graph, _, _) = noisy_square(10, 1, Some(z));
    let report = graph.optimize(&SolverOptions::default()).unwrap();
    let after = mean_error(&graph, &truth);
    assert!(
        end_before > 0.3,
        "the test needs visible drift, got {end_before}"
    );
    assert!(
        after < 0.6 * drift_before,
        "loop not closed: mean error before {drift_before} m, after {after} m"
    );
    assert!(report.final_cost < report.initial_cost);
    // The loop closure residual is small at the optimum.
    let end = graph.pose(VertexId(40)).unwrap();
    assert!((end.x_m).hypot(end.y_m) < 0.05, "end {end:?}");
    // Without the loop closure the optimum is the odometry chain itself.
    let r = truth_graph.optimize(&SolverOptions::default()).unwrap();
    assert!(r.final_cost < 1e-12);
}

#[test]
fn outlier_loop_closure_is_rejected() {
    let truth_z = {
        let (_, truth, _) = noisy_square(10, 2, None);
        truth.last().unwrap().between(&truth[0])
    };
    let (mut graph, truth, good) = noisy_square(10, 2, Some(truth_z));
    // A wrong loop closure: claims node 20 (far corner) coincides with node 5.
    let bad = graph
        .add_constraint(constraint(
            VertexId(20),
            VertexId(5),
            Pose2::new(0.5, 0.2, 0.3),
            diagonal_information(1000.0, 4000.0),
            ConstraintKind::LoopClosure,
            RobustKernel::Cauchy { c: 3.0 },
        ))
        .unwrap();
    let options = SolverOptions {
        outlier_squared_error: 50.0,
        ..SolverOptions::default()
    };
    let report = graph.optimize(&options).unwrap();
    assert_eq!(report.rejected, vec![bad], "report {report:?}");
    assert!(graph.constraints()[good.unwrap().0 as usize].active);
    // The result equals the solution without the wrong constraint.
    let (mut clean, _, _) = noisy_square(10, 2, Some(truth_z));
    clean.optimize(&options).unwrap();
    for i in 0..clean.num_vertices() {
        let (p, q) = (
            graph.pose(VertexId(i as u32)).unwrap(),
            clean.pose(VertexId(i as u32)).unwrap(),
        );
        assert!(
            (p.x_m - q.x_m).hypot(p.y_m - q.y_m) < 1e-3,
            "vertex {i}: {p:?} vs {q:?}"
        );
    }
    assert!(mean_error(&graph, &truth) < 0.3);
}

/// Dense Gauss-Newton with numeric Jacobians and nalgebra's Cholesky as a reference.
fn dense_reference(graph: &PoseGraph) -> Vec<Pose2> {
    use nalgebra::{DMatrix, DVector};
    let n = graph.num_vertices();
    let mut poses: Vec<Pose2> = (0..n)
        .map(|i| graph.pose(VertexId(i as u32)).unwrap())
        .collect();
    let free: Vec<usize> = (0..n)
        .filter(|&i| !graph.is_fixed(VertexId(i as u32)))
        .collect();
    let col_of = |i: usize| free.iter().position(|&f| f == i);
    for _ in 0..30 {
        let dim = 3 * free.len();
        let mut h = DMatrix::<f64>::zeros(dim, dim);
        let mut g = DVector::<f64>::zeros(dim);
        for c in graph.constraints() {
            let (a, b) = (c.from.0 as usize, c.to.0 as usize);
            let e = factor::residual(&poses[a], &poses[b], &c.from_from_to);
            let mut j = DMatrix::<f64>::zeros(3, dim);
            for (vertex, is_a) in [(a, true), (b, false)] {
                let Some(col) = col_of(vertex) else { continue };
                for k in 0..3 {
                    let eps = 1e-6;
                    let mut plus = poses.clone();
                    let mut minus = poses.clone();
                    for (p, s) in [(&mut plus, eps), (&mut minus, -eps)] {
                        let q = &mut p[vertex];
                        match k {
                            0 => q.x_m += s,
                            1 => q.y_m += s,
                            _ => q.theta_rad += s,
                        }
                    }
                    let (ep, em) = if is_a {
                        (
                            factor::residual(&plus[a], &poses[b], &c.from_from_to),
                            factor::residual(&minus[a], &poses[b], &c.from_from_to),
                        )
                    } else {
                        (
                            factor::residual(&poses[a], &plus[b], &c.from_from_to),
                            factor::residual(&poses[a], &minus[b], &c.from_from_to),
                        )
                    };
                    for r in 0..3 {
                        j[(r, 3 * col + k)] += normalize_angle(ep[r] - em[r]) / (2.0 * eps);
                    }
                }
            }
            let omega = DMatrix::from_fn(3, 3, |r, cc| c.information[r][cc]);
            let ev = DVector::from_column_slice(&e);
            h += j.transpose() * &omega * &j;
            g += j.transpose() * &omega * ev;
        }
        let step = h.cholesky().unwrap().solve(&(-g));
        for (k, &i) in free.iter().enumerate() {
            poses[i].x_m += step[3 * k];
            poses[i].y_m += step[3 * k + 1];
            poses[i].theta_rad = normalize_angle(poses[i].theta_rad + step[3 * k + 2]);
        }
    }
    poses
}

#[test]
fn sparse_solver_matches_dense_solve() {
    let z = Pose2::new(0.1, -0.2, 0.05);
    let (mut graph, _, _) = noisy_square(3, 3, Some(z));
    // Plain least squares everywhere so both solvers minimise the same cost.
    let plain: Vec<Constraint> = graph
        .constraints()
        .iter()
        .map(|c| Constraint {
            kernel: RobustKernel::None,
            ..*c
        })
        .collect();
    let mut fresh = PoseGraph::new();
    for i in 0..graph.num_vertices() {
        let id = VertexId(i as u32);
        fresh.add_vertex(graph.pose(id).unwrap(), graph.is_fixed(id));
    }
    for c in plain {
        fresh.add_constraint(c).unwrap();
    }
    graph = fresh;
    let reference = dense_reference(&graph);
    graph
        .optimize(&SolverOptions {
            max_iterations: 100,
            relative_cost_tolerance: 1e-15,
            ..SolverOptions::default()
        })
        .unwrap();
    for (i, r) in reference.iter().enumerate() {
        let p = graph.pose(VertexId(i as u32)).unwrap();
        assert!(
            (p.x_m - r.x_m).abs() < 1e-6 && (p.y_m - r.y_m).abs() < 1e-6,
            "vertex {i}: {p:?} vs {r:?}"
        );
        assert!(
            normalize_angle(p.theta_rad - r.theta_rad).abs() < 1e-6,
            "vertex {i}: {p:?} vs {r:?}"
        );
    }
}

#[test]
fn invalid_constraints_are_refused() {
    let mut g = PoseGraph::new();
    let a = g.add_vertex(Pose2::IDENTITY, true);
    let b = g.add_vertex(Pose2::IDENTITY, false);
    let info = diagonal_information(1.0, 1.0);
    let ok = constraint(
        a,
        b,
        Pose2::IDENTITY,
        info,
        ConstraintKind::Consecutive,
        RobustKernel::None,
    );
    assert!(matches!(
        g.add_constraint(Constraint {
            to: VertexId(9),
            ..ok
        }),
        Err(PoseGraphError::UnknownVertex(9, 2))
    ));
    assert!(matches!(
        g.add_constraint(Constraint { to: a, ..ok }),
        Err(PoseGraphError::SelfLoop(0))
    ));
    let mut bad_info = info;
    bad_info[0][0] = -1.0;
    assert!(matches!(
        g.add_constraint(Constraint {
            information: bad_info,
            ..ok
        }),
        Err(PoseGraphError::BadInformation(_))
    ));
    let nan = Pose2 {
        x_m: f64::NAN,
        ..Pose2::IDENTITY
    };
    assert!(matches!(
        g.add_constraint(Constraint {
            from_from_to: nan,
            ..ok
        }),
        Err(PoseGraphError::BadMeasurement(_))
    ));
    assert!(g.add_constraint(ok).is_ok());
}
