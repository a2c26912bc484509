//! The envelope around every message, and the one encode/decode pair.
//!
//! Layout (postcard 1.0 wire format, fields back to back, no padding):
//!
//! | field      | postcard type          | notes                                         |
//! |------------|------------------------|-----------------------------------------------|
//! | `version`  | `u16` varint           | read first; anything but [`PROTOCOL_VERSION`] is rejected before the rest is parsed |
//! | `kind`     | `u8` (one raw byte)    | [`MessageKind`] number, frozen                |
//! | `sender`   | enum: varint tag + varint `u16` | [`NodeId`]                           |
//! | `seq`      | `u64` varint           | per sender and kind, starts at 0, +1 a message |
//! | `stamp_ns` | `u64` varint           | sender's clock, nanoseconds                   |
//! | `payload`  | the message's own postcard encoding |                                  |
//!
//! Versioning rule: a change that alters how any existing byte is read bumps
//! [`PROTOCOL_VERSION`]; new message kinds may be added under the same version (old nodes
//! reject them with [`WireError::UnknownKind`], which callers treat as "not for me").

use serde::de::DeserializeOwned;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::error::WireError;
use crate::ids::NodeId;
use crate::{MAX_MESSAGE_BYTES, PROTOCOL_VERSION};

/// The type of the payload, one byte on the wire. The numbers are frozen: never reuse one.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
#[repr(u8)]
pub enum MessageKind {
    LaserScan = 1,
    Odometry = 2,
    Gyro = 3,
    Sonar = 4,
    PoseEstimate = 5,
    SubmapChunk = 6,
    Status = 7,
    Command = 8,
    LinkQuality = 9,
    ObjectOfInterest = 10,
    RelayTelemetry = 11,
}

impl MessageKind {
    pub const ALL: [MessageKind; 11] = [
        MessageKind::LaserScan,
        MessageKind::Odometry,
        MessageKind::Gyro,
        MessageKind::Sonar,
        MessageKind::PoseEstimate,
        MessageKind::SubmapChunk,
        MessageKind::Status,
        MessageKind::Command,
        MessageKind::LinkQuality,
        MessageKind::ObjectOfInterest,
        MessageKind::RelayTelemetry,
    ];

    pub const fn as_u8(self) -> u8 {
        self as u8
    }
}

impl TryFrom<u8> for MessageKind {
    type Error = WireError;
    fn try_from(b: u8) -> Result<Self, Self::Error> {
        MessageKind::ALL
            .into_iter()
            .find(|k| k.as_u8() == b)
            .ok_or(WireError::UnknownKind(b))
    }
}

impl Serialize for MessageKind {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_u8(self.as_u8())
    }
}

impl<'de> Deserialize<'de> for MessageKind {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let b = u8::deserialize(d)?;
        MessageKind::try_from(b).map_err(serde::de::Error::custom)
    }
}

/// A payload type that can travel in an [`Envelope`].
pub trait Message: Serialize + DeserializeOwned {
    const KIND: MessageKind;

    /// Checks what the type system cannot (finite numbers, ranges, lengths). Called by
    /// [`encode`] (never send garbage) and [`decode`] (never accept it).
    fn validate(&self) -> Result<(), WireError>;
}

/// Every message on the mesh.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Envelope<P> {
    pub version: u16,
    pub kind: MessageKind,
    pub sender: NodeId,
    pub seq: u64,
    pub stamp_ns: u64,
    pub payload: P,
}

impl<P: Message> Envelope<P> {
    /// An envelope of this build's protocol version and the payload's kind.
    pub fn new(sender: NodeId, seq: u64, stamp_ns: u64, payload: P) -> Self {
        Self {
            version: PROTOCOL_VERSION,
            kind: P::KIND,
            sender,
            seq,
            stamp_ns,
            payload,
        }
    }

    pub fn header(&self) -> Header {
        Header {
            version: self.version,
            kind: self.kind,
            sender: self.sender,
            seq: self.seq,
            stamp_ns: self.stamp_ns,
        }
    }
}

/// The envelope without its payload: enough to route, count and de-duplicate.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct Header {
    pub version: u16,
    pub kind: MessageKind,
    pub sender: NodeId,
    pub seq: u64,
    pub stamp_ns: u64,
}

/// What follows the version: decoded only once the version is known.
#[derive(Deserialize)]
struct HeaderRest {
    kind: u8,
    sender: NodeId,
    seq: u64,
    stamp_ns: u64,
}

/// Encodes an envelope. Refuses envelopes whose `version`/`kind` are not this build's and
/// payloads that fail [`Message::validate`], and anything over [`MAX_MESSAGE_BYTES`].
pub fn encode<P: Message>(env: &Envelope<P>) -> Result<Vec<u8>, WireError> {
    if env.version != PROTOCOL_VERSION {
        return Err(WireError::UnknownVersion(env.version));
    }
    if env.kind != P::KIND {
        return Err(WireError::WrongKind {
            expected: P::KIND,
            found: env.kind,
        });
    }
    env.payload.validate()?;
    let bytes = postcard::to_stdvec(env)?;
    if bytes.len() > MAX_MESSAGE_BYTES {
        return Err(WireError::Oversize {
            len: bytes.len(),
            max: MAX_MESSAGE_BYTES,
        });
    }
    Ok(bytes)
}

/// Reads the header and returns it with the payload bytes.
fn split_header(bytes: &[u8]) -> Result<(Header, &[u8]), WireError> {
    if bytes.len() > MAX_MESSAGE_BYTES {
        return Err(WireError::Oversize {
            len: bytes.len(),
            max: MAX_MESSAGE_BYTES,
        });
    }
    let (version, rest) = postcard::take_from_bytes::<u16>(bytes)?;
    if version != PROTOCOL_VERSION {
        return Err(WireError::UnknownVersion(version));
    }
    let (h, rest) = postcard::take_from_bytes::<HeaderRest>(rest)?;
    let kind = MessageKind::try_from(h.kind)?;
    let header = Header {
        version,
        kind,
        sender: h.sender,
        seq: h.seq,
        stamp_ns: h.stamp_ns,
    };
    Ok((header, rest))
}

/// The header of an encoded envelope, without decoding the payload. Checks size, version
/// and kind number, nothing about the payload.
pub fn peek_header(bytes: &[u8]) -> Result<Header, WireError> {
    split_header(bytes).map(|(h, _)| h)
}

/// Decodes an envelope holding a `P`. Order of checks: size, version, header, kind,
/// payload, trailing bytes, payload validation. Never panics.
pub fn decode<P: Message>(bytes: &[u8]) -> Result<Envelope<P>, WireError> {
    let (header, rest) = split_header(bytes)?;
    if header.kind != P::KIND {
        return Err(WireError::WrongKind {
            expected: P::KIND,
            found: header.kind,
        });
    }
    let (payload, rest) = postcard::take_from_bytes::<P>(rest)?;
    if !rest.is_empty() {
        return Err(WireError::TrailingBytes(rest.len()));
    }
    payload.validate()?;
    Ok(Envelope {
        version: header.version,
        kind: header.kind,
        sender: header.sender,
        seq: header.seq,
        stamp_ns: header.stamp_ns,
        payload,
    })
}

/// [`encode`], then COBS-framed with a trailing `0x00` delimiter, for byte-stream links
/// (serial radios) where frames must be found again after a lost byte.
pub fn encode_cobs<P: Message>(env: &Envelope<P>) -> Result<Vec<u8>, WireError> {
    let bytes = encode(env)?;
    let mut framed = cobs::encode_vec(&bytes);
    framed.push(0);
    Ok(framed)
}

/// Decodes one COBS frame (with or without its trailing `0x00`) made by [`encode_cobs`].
pub fn decode_cobs<P: Message>(frame: &[u8]) -> Result<Envelope<P>, WireError> {
    let body = frame.strip_suffix(&[0]).unwrap_or(frame);
    // COBS adds at most one byte per 254, so a frame that long cannot hold a valid message.
    let max_framed = MAX_MESSAGE_BYTES + MAX_MESSAGE_BYTES / 254 + 1;
    if body.len() > max_framed {
        return Err(WireError::Oversize {
            len: body.len(),
            max: max_framed,
        });
    }
    if body.contains(&0) {
        return Err(WireError::Framing("0x00 inside a frame".to_owned()));
    }
    let bytes = cobs::decode_vec(body).map_err(|e| WireError::Framing(format!("{e:?}")))?;
    decode(&bytes)
}
