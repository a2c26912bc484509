//! Results of inter-robot sub-map matching, kept by content: a pair's match is a pure
//! function of the two sub-maps (and the matching options), so a result found once holds
//! wherever and whenever the same two sub-maps meet again (a re-run of the merge with other
//! consistency or graph parameters, a new master). The merger fills it as it matches and
//! consults it before matching.

use super::matcher::PairMatch;
use super::options::InterMatchOptions;
use std::collections::BTreeMap;

/// The content hashes of a pair's two sub-maps, in the pair's order (`a`, then `b`).
pub type PairHashes = ([u8; 32], [u8; 32]);

/// Matching results by content, valid for one set of matching options.
#[derive(Debug, Clone, PartialEq)]
pub struct MatchCache {
    /// The options the results were found with.
    pub matching: InterMatchOptions,
    /// `None`: the pair was tried and did not match.
    pub results: BTreeMap<PairHashes, Option<PairMatch>>,
}

impl MatchCache {
    #[must_use]
    pub fn new(matching: InterMatchOptions) -> Self {
        Self {
            matching,
            results: BTreeMap::new(),
        }
    }
}
