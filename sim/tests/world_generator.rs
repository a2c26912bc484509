//! The procedural generator: deterministic for a seed, every object of interest reachable
//! from home, and the shipped example worlds identical to what the generator makes.

use meshslam_sim::robot::DiffDriveParams;
use meshslam_sim::world::generate::{SHIPPED, WorldKind, generate, shipped_dir};
use meshslam_sim::world::map_server;
use meshslam_sim::world::{Cell, Reachability, load_site, sidecar_text, site_paths};

#[test]
fn same_seed_same_site_other_seed_other_site() {
    let a = generate(WorldKind::Small, 11, "a").unwrap();
    let b = generate(WorldKind::Small, 11, "a").unwrap();
    let c = generate(WorldKind::Small, 12, "a").unwrap();
    assert_eq!(a, b);
    assert_ne!(a.world, c.world);
    assert_ne!(a.marks, c.marks);
}

#[test]
fn every_object_is_reachable_from_home_and_the_site_has_damage() {
    let radius = DiffDriveParams::default().radius_m;
    for seed in 0..6 {
        for kind in [WorldKind::Small, WorldKind::Office] {
            let site = generate(kind, seed, "t").unwrap();
            let m = &site.marks;
            let reach = Reachability::compute(&site.world, [m.home.x_m, m.home.y_m], radius);
            let p = kind.params();
            assert_eq!(m.objects.len(), p.victims + p.hazards);
            for o in &m.objects {
                assert!(
                    reach.is_reachable_m(o.x_m, o.y_m),
                    "{kind:?} seed {seed}: object {o:?}"
                );
            }
            for d in &m.docks {
                assert!(
                    reach.is_reachable_m(d.x_m, d.y_m),
                    "{kind:?} seed {seed}: dock {d:?}"
                );
            }
            let [free, wall, rubble, unknown] = site.world.cell_counts();
            assert!(
                wall > 0 && rubble > 0 && unknown > 0,
                "{kind:?} seed {seed}"
            );
            // Most of the floor is reachable, not just a pocket around home.
            assert!(
                reach.count() as f64 > 0.5 * free as f64,
                "{kind:?} seed {seed}: {} of {free} free cells reachable",
                reach.count()
            );
            // The outer wall is closed: no free cell touches the unknown outside.
            let w = &site.world;
            for iy in 0..w.height() as i64 {
                for ix in 0..w.width() as i64 {
                    if w.cell(ix, iy) == Cell::Free {
                        for (dx, dy) in [(1, 0), (-1, 0), (0, 1), (0, -1)] {
                            assert_ne!(w.cell(ix + dx, iy + dy), Cell::Unknown, "({ix}, {iy})");
                        }
                    }
                }
            }
        }
    }
}

#[test]
fn shipped_worlds_equal_the_generator_output() {
    for (stem, kind, seed) in SHIPPED {
        let [yaml, _, toml] = site_paths(&shipped_dir(), stem);
        let shipped = load_site(&yaml).unwrap_or_else(|e| {
            panic!("{e}: regenerate with `cargo run -p meshslam-sim -- world shipped`")
        });
        let fresh = generate(kind, seed, stem).unwrap();
        assert_eq!(
            shipped.world, fresh.world,
            "{stem}: cells drifted from the generator"
        );
        assert_eq!(shipped.marks, fresh.marks, "{stem}: marks drifted");
        assert_eq!(shipped.generated, fresh.generated, "{stem}");
        let yaml_text = std::fs::read_to_string(&yaml).unwrap();
        assert_eq!(
            yaml_text,
            map_server::yaml_text(&fresh.world, &format!("{stem}.png"))
        );
        assert_eq!(
            std::fs::read_to_string(&toml).unwrap(),
            sidecar_text(&fresh).unwrap()
        );
    }
}
