//! The merge command's match cache on disk (`--match-cache FILE`): JSON, versioned,
//! strictly read. Re-running the merge with other consistency or graph parameters then
//! skips the matching, which is most of its time; a cache found with other matching
//! options is not used (the command says so).

use std::path::Path;

use anyhow::Context as _;
use meshslam_slam::merge::matcher::PairMatch;
use meshslam_slam::merge::options::InterMatchOptions;
use meshslam_slam::merge::{MatchCache, PairHashes};
use serde::{Deserialize, Serialize};

const VERSION: u32 = 1;

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct CacheFile {
    version: u32,
    matching: InterMatchOptions,
    results: Vec<Entry>,
}

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct Entry {
    a: [u8; 32],
    b: [u8; 32],
    /// `null`: tried, no match.
    result: Option<PairMatch>,
}

/// Reads a cache file; `Ok(None)` when there is none yet.
///
/// # Errors
/// An unreadable or malformed file, or another format version.
pub fn read(path: &Path) -> anyhow::Result<Option<MatchCache>> {
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(e).with_context(|| format!("cannot read {}", path.display())),
    };
    let file: CacheFile = serde_json::from_str(&text)
        .with_context(|| format!("{}: not a merge match cache", path.display()))?;
    anyhow::ensure!(
        file.version == VERSION,
        "{}: match cache version {} (this build reads {VERSION})",
        path.display(),
        file.version
    );
    let mut cache = MatchCache::new(file.matching);
    for e in file.results {
        let key: PairHashes = (e.a, e.b);
        cache.results.insert(key, e.result);
    }
    Ok(Some(cache))
}

/// Writes `cache` to `path` (replaced atomically).
///
/// # Errors
/// An unwritable file.
pub fn write(path: &Path, cache: &MatchCache) -> anyhow::Result<()> {
    let file = CacheFile {
        version: VERSION,
        matching: cache.matching.clone(),
        results: cache
            .results
            .iter()
            .map(|((a, b), result)| Entry {
                a: *a,
                b: *b,
                result: *result,
            })
            .collect(),
    };
    let text = serde_json::to_string(&file).context("encode the match cache")?;
    crate::impair::feed::replace_file(path, text.as_bytes())
        .with_context(|| format!("cannot write {}", path.display()))
}
