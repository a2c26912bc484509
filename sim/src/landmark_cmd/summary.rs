//! The per-robot table printed at the end of `meshslam-sim landmark`.

use super::LandmarkReport;
use crate::metrics::ate::AteReport;

fn cell(report: Option<&AteReport>) -> String {
    report.map_or_else(
        || "      n/a      ".to_owned(),
        |r| format!("{:6.3} / {:6.3}", r.start_aligned.rmse_m, r.best_fit.rmse_m),
    )
}

pub(super) fn print(report: &LandmarkReport) {
    println!(
        "MR.CLAM landmark FastSLAM ({}, {} particles, seed {}), ATE RMSE in m: start-aligned / best-fit SE(2)",
        report.proposal, report.num_particles, report.seed
    );
    println!(
        "{:>5} {:>7} {:>17} {:>17} {:>17} {:>10} {:>8}",
        "robot", "matched", "filter (path)", "filter (online)", "odometry", "lm RMSE", "time s"
    );
    for r in &report.robots {
        let matched = r.filter.map_or(0, |f| f.start_aligned.matched);
        let lm = r
            .landmarks_start_aligned
            .map_or_else(|| "n/a".to_owned(), |l| format!("{:.3}", l.rmse_m));
        println!(
            "{:>5} {:>7} {:>17} {:>17} {:>17} {:>10} {:>8.2}",
            r.robot,
            matched,
            cell(r.filter.as_ref()),
            cell(r.filter_online.as_ref()),
            cell(r.odometry.as_ref()),
            lm,
            r.filter_wall_s
        );
    }
    println!(
        "total {:.2} s wall, peak RSS {}; outputs in {}",
        report.runtime_wall_s,
        report
            .peak_rss_mib
            .map_or_else(|| "n/a".to_owned(), |m| format!("{m:.1} MiB")),
        report.out_dir.display()
    );
}
