//! CPU time and peak memory of this process, from `/proc` (Linux). Reading `/proc` keeps the
//! crate free of `unsafe` (getrusage would need libc calls).

/// Peak resident set size (`VmHWM` in `/proc/self/status`), bytes; `None` off Linux.
#[must_use]
pub fn peak_rss_bytes() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib * 1024)
}

/// User + system CPU time of the whole process (all threads), seconds; `None` off Linux.
/// `/proc/<pid>/stat` reports clock ticks in USER_HZ, which the kernel ABI fixes at 100.
#[must_use]
pub fn cpu_time_s() -> Option<f64> {
    const USER_HZ: f64 = 100.0;
    let stat = std::fs::read_to_string("/proc/self/stat").ok()?;
    // The command name (field 2) is in parentheses and may contain spaces: split after it.
    let rest = &stat[stat.rfind(')')? + 1..];
    let fields: Vec<&str> = rest.split_whitespace().collect();
    // After the name, field 3 (state) is index 0, so utime (14) is 11 and stime (15) is 12.
    let utime: u64 = fields.get(11)?.parse().ok()?;
    let stime: u64 = fields.get(12)?.parse().ok()?;
    Some((utime + stime) as f64 / USER_HZ)
}
