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
    if !report.robots.is_empty() {
        print_runs("alone", &report.robots, report);
    }
    if let Some(t) = &report.together {
        println!(
            "together: landmark maps shared every {} s of log time, loss {}, fusion {:?}, {} exchanges",
            t.exchange.period_s, t.exchange.loss_fraction, t.exchange.fusion, t.exchanges
        );
        print_runs("together", &t.robots, report);
        println!(
            "{:>5} {:>9} {:>11} {:>9} {:>11} {:>6} {:>6} {:>8}",
            "robot",
            "msgs sent",
            "bytes sent",
            "msgs recv",
            "bytes recv",
            "lost",
            "errors",
            "lm held"
        );
        for x in &t.traffic {
            println!(
                "{:>5} {:>9} {:>11} {:>9} {:>11} {:>6} {:>6} {:>8}",
                x.robot,
                x.messages_sent,
                x.bytes_sent,
                x.messages_received,
                x.bytes_received,
                x.messages_lost,
                x.decode_errors,
                x.landmarks_held
            );
        }
    }
    if !report.comparison.is_empty() {
        let f = |v: Option<f64>| v.map_or_else(|| "n/a".to_owned(), |v| format!("{v:.3}"));
        println!("alone vs together, ATE RMSE m (start-aligned, best-fit) and landmark RMSE m");
        println!(
            "{:>5} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>10}",
            "robot", "alone", "togeth.", "alone bf", "tog. bf", "lm alone", "lm tog.", "kB sent"
        );
        let mut sums = [0.0f64; 6];
        let mut n = 0usize;
        for c in &report.comparison {
            let cells = [
                c.ate_alone_start_aligned_m,
                c.ate_together_start_aligned_m,
                c.ate_alone_best_fit_m,
                c.ate_together_best_fit_m,
                c.landmark_rmse_alone_m,
                c.landmark_rmse_together_m,
            ];
            if cells.iter().all(Option::is_some) {
                n += 1;
                for (s, v) in sums.iter_mut().zip(cells) {
                    *s += v.unwrap_or(0.0);
                }
            }
            println!(
                "{:>5} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8} {:>10.1}",
                c.robot,
                f(cells[0]),
                f(cells[1]),
                f(cells[2]),
                f(cells[3]),
                f(cells[4]),
                f(cells[5]),
                c.bytes_sent as f64 / 1000.0
            );
        }
        if n > 0 {
            let m = sums.map(|s| format!("{:.3}", s / n as f64));
            println!(
                "{:>5} {:>8} {:>8} {:>8} {:>8} {:>8} {:>8}",
                "mean", m[0], m[1], m[2], m[3], m[4], m[5]
            );
        }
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

fn print_runs(label: &str, runs: &[super::RobotRun], report: &LandmarkReport) {
    println!(
        "MR.CLAM landmark FastSLAM, {label} ({}, {} particles, seed {}), ATE RMSE in m: start-aligned / best-fit SE(2)",
        report.proposal, report.num_particles, report.seed
    );
    println!(
        "{:>5} {:>7} {:>17} {:>17} {:>17} {:>10} {:>8}",
        "robot", "matched", "filter (path)", "filter (online)", "odometry", "lm RMSE", "time s"
    );
    for r in runs {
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
}
