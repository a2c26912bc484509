//! `#[serde(with = "crate::delta_serde")]` for a scan's quantised ranges: each range is
//! sent as its difference from the previous beam's (the first from 0), as a postcard
//! zigzag varint `i32`. Neighbouring beams on one surface differ by a few steps, so most
//! ranges take one byte instead of two: on the real Intel and MIT-CSAIL logs this is 42 %
//! fewer bytes per scan (docs/wire.md). Hand-written: no crate does delta coding inside a
//! serde field.

use std::fmt;

use serde::de::{self, SeqAccess, Visitor};
use serde::ser::SerializeSeq;
use serde::{Deserializer, Serializer};

pub(crate) fn serialize<S: Serializer>(ranges: &[u16], s: S) -> Result<S::Ok, S::Error> {
    let mut seq = s.serialize_seq(Some(ranges.len()))?;
    let mut prev = 0i32;
    for &r in ranges {
        seq.serialize_element(&(i32::from(r) - prev))?;
        prev = i32::from(r);
    }
    seq.end()
}

pub(crate) fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<u16>, D::Error> {
    d.deserialize_seq(DeltaVisitor)
}

struct DeltaVisitor;

impl<'de> Visitor<'de> for DeltaVisitor {
    type Value = Vec<u16>;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("a sequence of range deltas")
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Vec<u16>, A::Error> {
        // Capped pre-allocation: a lying length cannot exhaust memory.
        let mut out = Vec::with_capacity(seq.size_hint().unwrap_or(0).min(8192));
        let mut prev = 0i64;
        while let Some(d) = seq.next_element::<i32>()? {
            let r = prev + i64::from(d);
            let r = u16::try_from(r).map_err(|_| {
                de::Error::custom(format!(
                    "range delta {d} at beam {} leaves 0..=65535",
                    out.len()
                ))
            })?;
            out.push(r);
            prev = i64::from(r);
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use serde::{Deserialize, Serialize};

    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    struct R(#[serde(with = "super")] Vec<u16>);

    #[test]
    fn round_trip_and_size() {
        for v in [
            vec![],
            vec![0],
            vec![65535, 0, 65535],
            vec![1000, 1001, 1003, 999, 0, 1000],
        ] {
            let bytes = postcard::to_stdvec(&R(v.clone())).unwrap();
            assert_eq!(postcard::from_bytes::<R>(&bytes).unwrap(), R(v));
        }
        // A smooth wall: one byte a beam after the first.
        let wall: Vec<u16> = (0..100).map(|i| 2000 + i).collect();
        let bytes = postcard::to_stdvec(&R(wall)).unwrap();
        assert_eq!(bytes.len(), 1 + 2 + 99);
    }

    #[test]
    fn out_of_range_deltas_are_errors() {
        #[derive(Serialize)]
        struct Raw(Vec<i32>);
        for raw in [vec![-1], vec![65535, 1], vec![i32::MAX], vec![10, i32::MIN]] {
            let bytes = postcard::to_stdvec(&Raw(raw.clone())).unwrap();
            assert!(postcard::from_bytes::<R>(&bytes).is_err(), "{raw:?}");
        }
    }
}
