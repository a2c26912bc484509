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
    GlobalMapSummary = 12,
    GlobalMapTile = 13,
    MapMark = 14,
    SensorFrame = 15,
    MotionRequest = 16,
    SubmapIndex = 17,
    SubmapRequest = 18,
    ConstraintDecision = 19,
    ConstraintList = 20,
    /// A robot's own landmark map (cooperative landmark SLAM; 22-23 are free).
    LandmarkMap = 21,
    /// The master's frontier split.
    FrontierAssignment = 24,
}

impl MessageKind {
    pub const ALL: [MessageKind; 22] = [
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
        MessageKind::GlobalMapSummary,
        MessageKind::GlobalMapTile,
        MessageKind::MapMark,
        MessageKind::SensorFrame,
        MessageKind::MotionRequest,
        MessageKind::SubmapIndex,
        MessageKind::SubmapRequest,
        MessageKind::ConstraintDecision,
        MessageKind::ConstraintList,
        MessageKind::FrontierAssignment,
        MessageKind::LandmarkMap,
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
    // Size first, then one exact allocation written by postcard's slice writer: refuses
    // oversize messages before writing them, and copies byte strings in bulk (growing a
    // Vec through `to_stdvec` pushes them byte by byte: 2.5x slower on a sub-map chunk).
    let len = postcard::experimental::serialized_size(env)?;
    if len > MAX_MESSAGE_BYTES {
        return Err(WireError::Oversize {
            len,
            max: MAX_MESSAGE_BYTES,
        });
    }
    let mut bytes = vec![0u8; len];
    let written = postcard::to_slice(env, &mut bytes)?.len();
    bytes.truncate(written);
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ids::RobotId;
    use crate::msg::sensor::{LaserScan, Odometry};
    use crate::samples;

    fn scan_env() -> Envelope<LaserScan> {
        Envelope::new(
            NodeId::Robot(RobotId(3)),
            41,
            1_000_000_007,
            samples::laser_scan_181(),
        )
    }

    #[test]
    fn round_trip_and_header() {
        let env = scan_env();
        let bytes = encode(&env).unwrap();
        assert_eq!(decode::<LaserScan>(&bytes).unwrap(), env);
        assert_eq!(peek_header(&bytes).unwrap(), env.header());
        // The version is the first byte (a one-byte varint), the kind the second.
        assert_eq!(u16::from(bytes[0]), PROTOCOL_VERSION);
        assert_eq!(bytes[1], MessageKind::LaserScan as u8);
    }

    #[test]
    fn trailing_bytes_are_rejected() {
        let mut bytes = encode(&scan_env()).unwrap();
        bytes.push(0);
        assert_eq!(
            decode::<LaserScan>(&bytes),
            Err(WireError::TrailingBytes(1))
        );
        bytes.extend_from_slice(&[1, 2, 3]);
        assert_eq!(
            decode::<LaserScan>(&bytes),
            Err(WireError::TrailingBytes(4))
        );
    }

    #[test]
    fn unknown_versions_are_rejected_before_the_rest() {
        let mut bytes = encode(&scan_env()).unwrap();
        // Versions 1 (before `SensorFrame::radio_links`), 2 (before `AssignedGoal::mark`),
        // 3 (before `Status::goal_mark`) and 4 (before the sub-maps' endpoint means), and
        // the next one.
        for v in [1, 2, 3, 4, 6] {
            bytes[0] = v;
            assert_eq!(
                decode::<LaserScan>(&bytes),
                Err(WireError::UnknownVersion(u16::from(v)))
            );
            assert_eq!(
                peek_header(&bytes),
                Err(WireError::UnknownVersion(u16::from(v)))
            );
        }
        // Version 300 (varint 0xac 0x02) followed by garbage: still UnknownVersion.
        let v300 = [0xac, 0x02, 0xff, 0xff];
        assert_eq!(
            decode::<LaserScan>(&v300),
            Err(WireError::UnknownVersion(300))
        );
        // Version 0 is not ours either.
        bytes[0] = 0;
        assert_eq!(
            decode::<LaserScan>(&bytes),
            Err(WireError::UnknownVersion(0))
        );
    }

    #[test]
    fn oversize_is_rejected_before_parsing() {
        let big = vec![0u8; MAX_MESSAGE_BYTES + 1];
        assert_eq!(
            decode::<LaserScan>(&big),
            Err(WireError::Oversize {
                len: MAX_MESSAGE_BYTES + 1,
                max: MAX_MESSAGE_BYTES
            })
        );
        assert!(matches!(peek_header(&big), Err(WireError::Oversize { .. })));
    }

    #[test]
    fn wrong_and_unknown_kinds_are_rejected() {
        let bytes = encode(&scan_env()).unwrap();
        assert_eq!(
            decode::<Odometry>(&bytes),
            Err(WireError::WrongKind {
                expected: MessageKind::Odometry,
                found: MessageKind::LaserScan
            })
        );
        let mut unknown = bytes.clone();
        unknown[1] = 200;
        assert_eq!(
            decode::<LaserScan>(&unknown),
            Err(WireError::UnknownKind(200))
        );
        unknown[1] = 0;
        assert_eq!(
            decode::<LaserScan>(&unknown),
            Err(WireError::UnknownKind(0))
        );
    }

    #[test]
    fn encode_refuses_bad_envelopes_and_payloads() {
        let mut env = scan_env();
        env.version = 6;
        assert_eq!(encode(&env), Err(WireError::UnknownVersion(6)));
        let mut env = scan_env();
        env.kind = MessageKind::Gyro;
        assert!(matches!(encode(&env), Err(WireError::WrongKind { .. })));
        let mut env = scan_env();
        env.payload.range_max_m = f32::NAN;
        assert!(matches!(
            encode(&env),
            Err(WireError::InvalidField {
                field: "range_max_m",
                ..
            })
        ));
    }

    #[test]
    fn decode_validates_fields() {
        // Bypass `encode`'s validation to put a NaN on the wire.
        let mut env = Envelope::new(
            NodeId::Robot(RobotId(1)),
            0,
            0,
            Odometry {
                x_m: 0.0,
                y_m: 0.0,
                theta_rad: 0.0,
                v_mps: 0.0,
                omega_radps: 0.0,
            },
        );
        env.payload.v_mps = f32::NAN;
        let bytes = postcard::to_stdvec(&env).unwrap();
        assert!(matches!(
            decode::<Odometry>(&bytes),
            Err(WireError::InvalidField { field: "v_mps", .. })
        ));
    }

    #[test]
    fn truncation_is_malformed() {
        let bytes = encode(&scan_env()).unwrap();
        for cut in 0..bytes.len() {
            assert!(
                matches!(
                    decode::<LaserScan>(&bytes[..cut]),
                    Err(WireError::Malformed(_))
                ),
                "cut at {cut}"
            );
        }
    }

    #[test]
    fn cobs_framing_round_trip() {
        let env = scan_env();
        let framed = encode_cobs(&env).unwrap();
        assert_eq!(framed.last(), Some(&0));
        assert!(!framed[..framed.len() - 1].contains(&0));
        assert_eq!(decode_cobs::<LaserScan>(&framed).unwrap(), env);
        assert_eq!(
            decode_cobs::<LaserScan>(&framed[..framed.len() - 1]).unwrap(),
            env
        );
        let mut broken = framed.clone();
        broken[3] = 0;
        assert!(decode_cobs::<LaserScan>(&broken).is_err());
    }
}
