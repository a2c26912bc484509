//! Cutting a log into consecutive segments of (nearly) equal scan counts.

use crate::dataset::SensorEvent;

/// `n` consecutive slices of `events`, each ending at a laser scan, with the scans shared
/// out as evenly as possible (the first segments get the remainder). Events after the last
/// scan go with the last segment. Fewer slices if there are fewer scans than `n`.
#[must_use]
pub fn split_by_scans(events: &[SensorEvent], n: usize) -> Vec<&[SensorEvent]> {
    let scan_positions: Vec<usize> = events
        .iter()
        .enumerate()
        .filter(|(_, e)| matches!(e, SensorEvent::Laser(_)))
        .map(|(i, _)| i)
        .collect();
    let total = scan_positions.len();
    let n = n.min(total).max(1);
    let mut out = Vec::with_capacity(n);
    let mut start = 0usize;
    let mut scans_done = 0usize;
    for k in 0..n {
        let count = total / n + usize::from(k < total % n);
        scans_done += count;
        let end = if k + 1 == n {
            events.len()
        } else {
            scan_positions
                .get(scans_done.saturating_sub(1))
                .map_or(events.len(), |&p| p + 1)
        };
        out.push(&events[start..end.max(start)]);
        start = end.max(start);
    }
    out
}
