//! `#[serde(with = "crate::bytes_serde")]` for `Vec<u8>` fields: serde's default treats a
//! `Vec<u8>` as a sequence and postcard then reads and writes it one element at a time;
//! as bytes it is one bulk copy. The postcard wire format is identical (varint length,
//! then the bytes), so this is purely a speed-up. This is what the `serde_bytes` crate
//! does; for one field type it is not worth another workspace dependency.

use std::fmt;

use serde::de::{self, SeqAccess, Visitor};
use serde::{Deserializer, Serializer};

pub(crate) fn serialize<S: Serializer>(bytes: &[u8], s: S) -> Result<S::Ok, S::Error> {
    s.serialize_bytes(bytes)
}

pub(crate) fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<u8>, D::Error> {
    d.deserialize_byte_buf(BytesVisitor)
}

struct BytesVisitor;

impl<'de> Visitor<'de> for BytesVisitor {
    type Value = Vec<u8>;

    fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("a byte string")
    }

    fn visit_bytes<E: de::Error>(self, v: &[u8]) -> Result<Vec<u8>, E> {
        Ok(v.to_vec())
    }

    fn visit_byte_buf<E: de::Error>(self, v: Vec<u8>) -> Result<Vec<u8>, E> {
        Ok(v)
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Vec<u8>, A::Error> {
        // Formats without a bytes type (JSON, for example) send a sequence. The pre-
        // allocation is capped so a lying size hint cannot exhaust memory.
        let mut out = Vec::with_capacity(seq.size_hint().unwrap_or(0).min(4096));
        while let Some(b) = seq.next_element()? {
            out.push(b);
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use serde::{Deserialize, Serialize};

    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    struct AsBytes(#[serde(with = "super")] Vec<u8>);

    #[derive(Debug, PartialEq, Serialize, Deserialize)]
    struct AsSeq(Vec<u8>);

    #[test]
    fn same_postcard_bytes_as_a_plain_vec() {
        for v in [vec![], vec![0u8, 1, 255], vec![7u8; 300]] {
            let a = postcard::to_stdvec(&AsBytes(v.clone())).unwrap();
            let b = postcard::to_stdvec(&AsSeq(v.clone())).unwrap();
            assert_eq!(a, b);
            assert_eq!(postcard::from_bytes::<AsBytes>(&b).unwrap(), AsBytes(v));
        }
    }
}
