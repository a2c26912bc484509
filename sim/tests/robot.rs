//! Differential-drive kinematics with collisions.

use meshslam_sim::robot::{CollisionResponse, DiffDrive, DiffDriveParams, Scene, VelocityCommand};
use meshslam_sim::world::Cell;
use meshslam_sim::world::World;
use meshslam_sim::world::generate::{WorldKind, generate};
use meshslam_slam::Pose2;
use rand::{Rng, SeedableRng};

fn room() -> World {
    let mut w = World::new(0.05, 0.0, 0.0, 200, 200, Cell::Wall).unwrap();
    w.fill_cells(1, 1, 199, 199, Cell::Free);
    w
}

#[test]
fn driving_into_a_wall_stops_at_the_body_radius() {
    let w = room();
    let params = DiffDriveParams {
        collision: CollisionResponse::Stop,
        ..DiffDriveParams::default()
    };
    let mut r = DiffDrive::new(params, Pose2::new(5.0, 5.0, 0.0));
    let mut collided = false;
    for _ in 0..200 {
        collided |= r
            .step(
                &Scene::world_only(&w),
                VelocityCommand {
                    v_mps: 1.0,
                    omega_radps: 0.0,
                },
                0.05,
            )
            .collided;
    }
    let x = r.pose().x_m;
    assert!(collided && r.collisions() > 0);
    assert!(
        x <= 9.95 - 0.25 && x > 9.95 - 0.25 - 0.03,
        "stopped at x = {x}"
    );
    assert_eq!(r.v_mps(), 0.0);
    assert!((r.distance_m() - (x - 5.0)).abs() < 1e-9);
}

#[test]
fn sliding_keeps_the_free_part_of_the_motion() {
    let w = room();
    let mut r = DiffDrive::new(DiffDriveParams::default(), Pose2::new(9.6, 5.0, 0.5));
    for _ in 0..40 {
        r.step(
            &Scene::world_only(&w),
            VelocityCommand {
                v_mps: 1.0,
                omega_radps: 0.0,
            },
            0.05,
        );
    }
    let p = r.pose();
    assert!(p.x_m <= 9.7 + 1e-9, "{p:?}");
    assert!(p.y_m > 5.5, "slid along the wall: {p:?}");
    assert!(r.collisions() > 0);
}

#[test]
fn random_driving_never_overlaps_an_obstacle() {
    let site = generate(WorldKind::Small, 5, "t").unwrap();
    let params = DiffDriveParams::default();
    let mut r = DiffDrive::new(params, site.marks.home);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
    let mut cmd = VelocityCommand::default();
    for k in 0..4000 {
        if k % 20 == 0 {
            cmd = VelocityCommand {
                v_mps: rng.random_range(-0.3..1.0),
                omega_radps: rng.random_range(-1.5..1.5),
            };
        }
        r.step(&Scene::world_only(&site.world), cmd, 0.05);
        let p = r.pose();
        assert!(
            site.world.disc_is_free(p.x_m, p.y_m, params.radius_m),
            "step {k}: {p:?}"
        );
    }
    assert!(r.distance_m() > 10.0, "it moved: {}", r.distance_m());
}
