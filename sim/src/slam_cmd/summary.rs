//! The summary table printed at the end of a run.

use super::SlamRunReport;

pub(super) fn print(r: &SlamRunReport) {
    println!("meshslam slam: {}", r.input.display());
    println!("  {:<28} {}", "engine", r.engine);
    println!("  {:<28} {}", "scans", r.scans);
    println!("  {:<28} {}", "odometry readings", r.log.num_odometry);
    println!("  {:<28} {}", "laser mounting", r.log.laser_offset_source);
    if r.log.skipped_count > 0 {
        println!(
            "  {:<28} {}",
            "skipped malformed records", r.log.skipped_count
        );
    }
    match &r.relations {
        Some(m) => {
            println!(
                "  {:<28} {} of {} (max stamp gap {:.6} s)",
                "relations matched", m.matched, m.relations, m.max_stamp_gap_s
            );
            println!(
                "  {:<28} {:.4} ± {:.4}",
                "translation error [m]", m.translation_m.mean, m.translation_m.std
            );
            println!(
                "  {:<28} {:.4} ± {:.4}",
                "translation error² [m²]",
                m.translation_squared_m2.mean,
                m.translation_squared_m2.std
            );
            println!(
                "  {:<28} {:.3} ± {:.3}",
                "rotation error [deg]", m.rotation_deg.mean, m.rotation_deg.std
            );
            println!(
                "  {:<28} {:.3} ± {:.3}",
                "rotation error² [deg²]", m.rotation_squared_deg2.mean, m.rotation_squared_deg2.std
            );
            println!(
                "  {:<28} {:.4}",
                "max translation error [m]", m.max_translation_m
            );
        }
        None => println!("  {:<28} none given", "relations"),
    }
    println!(
        "  {:<28} {:.2} (read {:.2}, engine {:.2})",
        "wall time [s]", r.runtime_wall_s, r.read_wall_s, r.engine_wall_s
    );
    if let Some(cpu) = r.cpu_s {
        println!("  {:<28} {cpu:.2}", "CPU time [s]");
    }
    if let Some(mib) = r.peak_rss_mib {
        println!("  {:<28} {mib:.1}", "peak RSS [MiB]");
    }
    match &r.map_note {
        Some(note) if !r.map_written => println!("  {:<28} none ({note})", "map"),
        _ => println!("  {:<28} map.pgm, map.yaml, map.png", "map"),
    }
    println!("  {:<28} {}", "output", r.out_dir.display());
}
