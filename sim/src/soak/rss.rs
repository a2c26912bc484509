//! The process's resident memory, read from `/proc/self/status` (Linux).

/// Resident set size now and its peak so far, KiB; `None` where `/proc` is missing.
#[must_use]
pub fn rss_kib() -> Option<(u64, u64)> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let field = |name: &str| {
        status
            .lines()
            .find_map(|l| l.strip_prefix(name))
            .and_then(|v| v.trim().trim_end_matches("kB").trim().parse::<u64>().ok())
    };
    Some((field("VmRSS:")?, field("VmHWM:")?))
}

#[cfg(test)]
mod tests {
    #[test]
    fn reads_a_plausible_rss_on_linux() {
        if let Some((rss, peak)) = super::rss_kib() {
            assert!(rss > 100 && peak >= rss, "{rss} {peak}");
        }
    }
}
