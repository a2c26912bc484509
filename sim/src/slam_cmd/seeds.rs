//! `meshslam-sim slam LOG --relations FILE --seeds A..B`: the robustness benchmark. The
//! engine's only randomness is its seed (proposal samples, resampling), so running one log
//! with many seeds shows how often the shipped defaults fail on it; a seed-0 figure alone
//! overstates a particle filter. The log is read once; each seed's outputs go to
//! `OUT/seed-N/` as a single run's would, and `OUT/seeds.json` holds the summary.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context as _;

use super::{SlamArgs, SlamRunReport, default_out_dir, read_inputs, run_seed};
use crate::output;

/// One seed's result.
#[derive(Debug, Clone, serde::Serialize)]
pub struct SeedResult {
    pub seed: u64,
    /// Mean absolute translational relation error, m (None without relations).
    pub translation_m: Option<f64>,
    pub translation_std_m: Option<f64>,
    pub rotation_deg: Option<f64>,
    pub max_translation_m: Option<f64>,
    pub failed: bool,
    pub engine_wall_s: f64,
    /// CPU time of this seed's run (process CPU after minus before).
    pub cpu_s: Option<f64>,
    pub loop_closures_accepted: Option<u64>,
}

/// The summary written as `seeds.json`.
#[derive(Debug, Clone, serde::Serialize)]
pub struct SeedsReport {
    pub input: PathBuf,
    pub relations_file: Option<PathBuf>,
    pub config: Option<PathBuf>,
    pub skip_scans: usize,
    pub max_scans: Option<usize>,
    pub fail_above_m: f64,
    pub seeds: Vec<SeedResult>,
    /// Over the seeds' mean translational errors.
    pub mean_m: Option<f64>,
    pub median_m: Option<f64>,
    pub worst_m: Option<f64>,
    pub worst_seed: Option<u64>,
    /// Seeds whose error is above `fail_above_m`.
    pub failed: usize,
    pub peak_rss_mib: Option<f64>,
    pub out_dir: PathBuf,
}

/// The seeds of `--seeds`, in the order given.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SeedList(pub Vec<u64>);

/// Parses `A..B` (B excluded) or a comma list; at most 1000 seeds.
///
/// # Errors
/// Not a range or list of integers, an empty range, too many seeds.
pub fn parse_seed_list(text: &str) -> Result<SeedList, String> {
    const MAX_SEEDS: usize = 1000;
    let bad = |what: &str| format!("--seeds {text:?}: {what} (expected A..B or a list like 0,3,7)");
    let seeds: Vec<u64> = if let Some((a, b)) = text.split_once("..") {
        let a: u64 = a.trim().parse().map_err(|_| bad("bad range start"))?;
        let b: u64 = b.trim().parse().map_err(|_| bad("bad range end"))?;
        if b <= a {
            return Err(bad("empty range"));
        }
        if b - a > MAX_SEEDS as u64 {
            return Err(bad("more than 1000 seeds"));
        }
        (a..b).collect()
    } else {
        text.split(',')
            .map(|s| s.trim().parse::<u64>().map_err(|_| bad("not an integer")))
            .collect::<Result<_, _>>()?
    };
    if seeds.is_empty() || seeds.len() > MAX_SEEDS {
        return Err(bad("between 1 and 1000 seeds"));
    }
    Ok(SeedList(seeds))
}

/// Runs every seed of `args.seeds` and writes `seeds.json`.
///
/// # Errors
/// As a single run; also when `--seeds` is missing.
pub fn run(args: &SlamArgs) -> anyhow::Result<SeedsReport> {
    let seeds = args
        .seeds
        .clone()
        .context("the seeds benchmark needs --seeds")?
        .0;
    let out_dir = args
        .out
        .clone()
        .unwrap_or_else(|| default_out_dir(&args.input));
    let inputs = read_inputs(args)?;
    let mut results = Vec::with_capacity(seeds.len());
    for &seed in &seeds {
        let started = Instant::now();
        let cpu_before = super::process_stats::cpu_time_s();
        let report = run_seed(
            args,
            &inputs,
            seed,
            &out_dir.join(format!("seed-{seed}")),
            started,
        )?;
        let result = seed_result(seed, &report, cpu_before, args.fail_above_m);
        println!(
            "seed {seed:>4}: {} ({:.1} s)",
            result
                .translation_m
                .map_or_else(|| "no relations".to_owned(), |m| format!("{m:.4} m")),
            result.engine_wall_s
        );
        results.push(result);
    }
    let report = summarize(args, results, &out_dir);
    output::metrics_json::write_json(&out_dir.join("seeds.json"), &report)?;
    Ok(report)
}

fn seed_result(
    seed: u64,
    report: &SlamRunReport,
    cpu_before: Option<f64>,
    fail_above_m: f64,
) -> SeedResult {
    let rel = report.relations.as_ref();
    let translation_m = rel.map(|r| r.translation_m.mean);
    SeedResult {
        seed,
        translation_m,
        translation_std_m: rel.map(|r| r.translation_m.std),
        rotation_deg: rel.map(|r| r.rotation_deg.mean),
        max_translation_m: rel.map(|r| r.max_translation_m),
        // A NaN error (nothing matched) is a failure too.
        failed: translation_m.is_some_and(|m| m.is_nan() || m > fail_above_m),
        engine_wall_s: report.engine_wall_s,
        cpu_s: report
            .cpu_s
            .zip(cpu_before)
            .map(|(after, before)| after - before),
        loop_closures_accepted: report
            .engine_stats
            .get("loop_closures_accepted")
            .and_then(serde_json::Value::as_u64),
    }
}

fn summarize(args: &SlamArgs, seeds: Vec<SeedResult>, out_dir: &Path) -> SeedsReport {
    let mut errors: Vec<(f64, u64)> = seeds
        .iter()
        .filter_map(|s| s.translation_m.map(|m| (m, s.seed)))
        .collect();
    errors.sort_by(|a, b| a.0.total_cmp(&b.0));
    let n = errors.len();
    let mean_m = (n > 0).then(|| errors.iter().map(|e| e.0).sum::<f64>() / n as f64);
    let median_m = (n > 0).then(|| {
        if n % 2 == 1 {
            errors[n / 2].0
        } else {
            0.5 * (errors[n / 2 - 1].0 + errors[n / 2].0)
        }
    });
    let worst = errors.last().copied();
    let peak = super::process_stats::peak_rss_bytes();
    SeedsReport {
        input: args.input.clone(),
        relations_file: args.relations.clone(),
        config: args.config.clone(),
        skip_scans: args.skip_scans,
        max_scans: args.max_scans,
        fail_above_m: args.fail_above_m,
        failed: seeds.iter().filter(|s| s.failed).count(),
        seeds,
        mean_m,
        median_m,
        worst_m: worst.map(|w| w.0),
        worst_seed: worst.map(|w| w.1),
        peak_rss_mib: peak.map(|b| b as f64 / (1024.0 * 1024.0)),
        out_dir: out_dir.to_path_buf(),
    }
}

/// Prints the seeds table.
pub fn print_summary(r: &SeedsReport) {
    println!(
        "meshslam slam, {} seeds: {}",
        r.seeds.len(),
        r.input.display()
    );
    println!(
        "  {:>6} {:>10} {:>10} {:>9} {:>9} {:>8}",
        "seed", "trans [m]", "max [m]", "rot [deg]", "wall [s]", "failed"
    );
    let opt = |v: Option<f64>, p: usize| v.map_or_else(|| "-".to_owned(), |v| format!("{v:.p$}"));
    for s in &r.seeds {
        println!(
            "  {:>6} {:>10} {:>10} {:>9} {:>9.1} {:>8}",
            s.seed,
            opt(s.translation_m, 4),
            opt(s.max_translation_m, 3),
            opt(s.rotation_deg, 3),
            s.engine_wall_s,
            if s.failed { "FAILED" } else { "" }
        );
    }
    println!(
        "  mean {} m, median {} m, worst {} m (seed {}), {} of {} above {} m",
        opt(r.mean_m, 4),
        opt(r.median_m, 4),
        opt(r.worst_m, 4),
        r.worst_seed
            .map_or_else(|| "-".to_owned(), |s| s.to_string()),
        r.failed,
        r.seeds.len(),
        r.fail_above_m
    );
    if let Some(mib) = r.peak_rss_mib {
        println!("  peak RSS {mib:.1} MiB (largest seed)");
    }
    println!("  output {}", r.out_dir.join("seeds.json").display());
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seed_lists_parse_and_bad_ones_say_why() {
        assert_eq!(parse_seed_list("0..4").unwrap().0, vec![0, 1, 2, 3]);
        assert_eq!(parse_seed_list("3, 7,9").unwrap().0, vec![3, 7, 9]);
        assert!(parse_seed_list("4..4").unwrap_err().contains("empty range"));
        assert!(parse_seed_list("a..3").unwrap_err().contains("range start"));
        assert!(
            parse_seed_list("1,x")
                .unwrap_err()
                .contains("not an integer")
        );
        assert!(parse_seed_list("0..5000").unwrap_err().contains("1000"));
    }
}
