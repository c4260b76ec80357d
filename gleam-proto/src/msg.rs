//! Messages, the versioned envelope and stream framing.
//!
//! A frame on a stream is `u32` little-endian body length, then the body:
//! `u8` protocol version, `u8` message kind, then the message's fields in
//! postcard encoding (the exact layout of every kind is in
//! `docs/protocol.md`). Decoding takes the negotiated version and who sent
//! the frame, and rejects kinds that version does not allow from that side.
//!
//! Limits (checked before anything is allocated from a length the peer
//! sent): a body is at most [`MAX_FRAME_BYTES`]; strings, lists and sample
//! counts have the limits of [`Limits`]. Decoding one frame allocates at most
//! the body itself plus, for a sample batch, `count · size_of::<Sample>()`
//! (48 bytes a sample, 4 times the wire size) when samples are decoded.

use serde::{de::DeserializeOwned, Deserialize, Serialize};

/// The largest frame body, bytes.
pub const MAX_FRAME_BYTES: usize = 256 * 1024;
/// Longest peer name, room name, target id (bytes of UTF-8).
pub const MAX_NAME_BYTES: usize = 64;
/// Longest human-readable reason (bytes of UTF-8).
pub const MAX_REASON_BYTES: usize = 512;
/// Most targets one peer observes.
pub const MAX_TARGETS: usize = 16;
/// Most samples in one batch (the wire limit; a host may set a lower one).
pub const MAX_BATCH_SAMPLES: usize = 16_384;
/// Most roster entries in one message.
pub const MAX_ROSTER: usize = 256;

/// Who sent a frame: some kinds are only allowed one way.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Sender {
    /// A peer (student device).
    Peer,
    /// The host.
    Host,
}

/// Reason codes of [`Reject`], [`BatchRejected`] and [`Bye`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[repr(u16)]
pub enum Code {
    /// Normal end (a peer leaving, the host shutting down).
    Normal = 0,
    /// The join proof did not verify: wrong room secret.
    BadSecret = 1,
    /// The room name does not match the host's.
    WrongRoom = 2,
    /// The peer speaks a protocol version the host does not.
    UnsupportedVersion = 3,
    /// The room is full.
    RoomFull = 4,
    /// A message broke the protocol (wrong kind, order, or malformed).
    ProtocolViolation = 5,
    /// A batch failed validation.
    InvalidBatch = 6,
    /// A batch exceeded the rate limit.
    RateLimited = 7,
    /// The host is shutting down.
    Shutdown = 8,
    /// The peer did not read its queue and was disconnected.
    TooSlow = 9,
    /// A field is out of its limits (names, targets, counts).
    LimitExceeded = 10,
}

impl Code {
    /// The code from its number.
    #[must_use]
    pub fn from_u16(v: u16) -> Option<Code> {
        use Code::*;
        Some(match v {
            0 => Normal,
            1 => BadSecret,
            2 => WrongRoom,
            3 => UnsupportedVersion,
            4 => RoomFull,
            5 => ProtocolViolation,
            6 => InvalidBatch,
            7 => RateLimited,
            8 => Shutdown,
            9 => TooSlow,
            10 => LimitExceeded,
            _ => return None,
        })
    }
}

/// Peer → host, first message of a connection.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Hello {
    /// The protocol version the peer speaks.
    pub version: u16,
    /// The room it wants to join.
    pub room: String,
    /// A name for people to read (need not be unique).
    pub peer_name: String,
    /// The probe ids it observes (1 to [`MAX_TARGETS`]).
    pub targets: Vec<String>,
    /// The peer's sample age limit, ms: the host drops batches older than
    /// this instead of sending them.
    pub max_age_ms: u32,
    /// HMAC-SHA256 proof of the room secret ([`crate::auth::peer_proof`]).
    pub proof: [u8; 32],
}

/// One peer as the roster lists it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct RosterEntry {
    /// Id the host gave it (the `source` of its batches).
    pub peer_id: u32,
    /// Its name.
    pub peer_name: String,
    /// What it observes.
    pub targets: Vec<String>,
}

/// Host → peer: joined.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Welcome {
    /// The id of this peer; its batches must carry it as `source`.
    pub peer_id: u32,
    /// The room.
    pub room: String,
    /// The host's clock at sending, ms (a first, uncompensated sync).
    pub host_time_ms: i64,
    /// Largest batch the host accepts, samples.
    pub max_batch_samples: u32,
    /// Most batches a second the host accepts from this peer.
    pub max_batches_per_s: u32,
    /// The peers already in the room.
    pub roster: Vec<RosterEntry>,
    /// HMAC-SHA256 proof that the host knows the secret
    /// ([`crate::auth::host_proof`]).
    pub proof: [u8; 32],
}

/// Host → peer: not joined; the connection closes after it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Reject {
    /// Why, as a code.
    pub code: Code,
    /// Why, for a person.
    pub reason: String,
}

/// Peer → host: a clock probe.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ClockPing {
    /// The peer's clock at sending, ms.
    pub peer_send_ms: i64,
}

/// Host → peer: the answer to a [`ClockPing`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct ClockPong {
    /// Echo of [`ClockPing::peer_send_ms`].
    pub peer_send_ms: i64,
    /// The host's clock when it answered, ms.
    pub host_ms: i64,
}

/// Either way: one frame's samples of one target.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SampleBatch {
    /// The peer that captured it (its [`Welcome::peer_id`]).
    pub source: u32,
    /// The probe id.
    pub target: String,
    /// The source's sequence number, +1 a batch.
    pub sequence: u32,
    /// Capture time in the host's clock, ms.
    pub capture_ms: i64,
    /// Camera position relative to the probe centre, metres (world axes).
    pub camera_from_probe: [f32; 3],
    /// The samples, 12 bytes each ([`crate::codec`]). On the wire: varint
    /// length, then the bytes (postcard's layout of a byte sequence, written
    /// in one piece).
    #[serde(with = "raw_bytes")]
    pub samples: Vec<u8>,
}

/// Serialises a `Vec<u8>` as one byte string rather than element by
/// element: the same postcard bytes (varint length + raw bytes), in one copy.
mod raw_bytes {
    use serde::{de, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(v: &[u8], s: S) -> Result<S::Ok, S::Error> {
        s.serialize_bytes(v)
    }

    struct V;

    impl<'de> de::Visitor<'de> for V {
        type Value = Vec<u8>;
        fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.write_str("a byte string")
        }
        fn visit_bytes<E: de::Error>(self, v: &[u8]) -> Result<Vec<u8>, E> {
            Ok(v.to_vec())
        }
        fn visit_byte_buf<E: de::Error>(self, v: Vec<u8>) -> Result<Vec<u8>, E> {
            Ok(v)
        }
        fn visit_borrowed_bytes<E: de::Error>(self, v: &'de [u8]) -> Result<Vec<u8>, E> {
            Ok(v.to_vec())
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<u8>, D::Error> {
        d.deserialize_byte_buf(V)
    }
}

impl SampleBatch {
    /// Samples in the batch (whole ones).
    #[must_use]
    pub fn sample_count(&self) -> usize {
        self.samples.len() / crate::codec::SAMPLE_BYTES
    }
}

/// Host → peer: a batch of yours was refused.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct BatchRejected {
    /// Its sequence number.
    pub sequence: u32,
    /// Why, as a code.
    pub code: Code,
    /// Why, for a person.
    pub reason: String,
}

/// Host → peer: who joined and left.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Roster {
    /// Peers that joined.
    pub joined: Vec<RosterEntry>,
    /// Ids of peers that left.
    pub left: Vec<u32>,
}

/// Either way: the sender is closing the connection.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Bye {
    /// Why, as a code.
    pub code: Code,
    /// Why, for a person.
    pub reason: String,
}

/// Every message of protocol version 1.
#[derive(Debug, Clone, PartialEq)]
pub enum Message {
    /// Kind 1, peer → host.
    Hello(Hello),
    /// Kind 2, host → peer.
    Welcome(Welcome),
    /// Kind 3, host → peer.
    Reject(Reject),
    /// Kind 4, peer → host.
    ClockPing(ClockPing),
    /// Kind 5, host → peer.
    ClockPong(ClockPong),
    /// Kind 6, either way.
    SampleBatch(SampleBatch),
    /// Kind 7, host → peer.
    BatchRejected(BatchRejected),
    /// Kind 8, host → peer.
    Roster(Roster),
    /// Kind 9, either way.
    Bye(Bye),
}

impl Message {
    /// The kind byte.
    #[must_use]
    pub fn kind(&self) -> u8 {
        match self {
            Message::Hello(_) => 1,
            Message::Welcome(_) => 2,
            Message::Reject(_) => 3,
            Message::ClockPing(_) => 4,
            Message::ClockPong(_) => 5,
            Message::SampleBatch(_) => 6,
            Message::BatchRejected(_) => 7,
            Message::Roster(_) => 8,
            Message::Bye(_) => 9,
        }
    }

    /// The message's name, for logs and errors.
    #[must_use]
    pub fn name(&self) -> &'static str {
        kind_name(self.kind())
    }
}

/// Name of a kind byte.
#[must_use]
pub fn kind_name(kind: u8) -> &'static str {
    match kind {
        1 => "hello",
        2 => "welcome",
        3 => "reject",
        4 => "clock-ping",
        5 => "clock-pong",
        6 => "sample-batch",
        7 => "batch-rejected",
        8 => "roster",
        9 => "bye",
        _ => "unknown",
    }
}

/// Whether version 1 allows `kind` from `sender`.
#[must_use]
pub fn allowed(version: u16, kind: u8, sender: Sender) -> bool {
    version == 1
        && match sender {
            Sender::Peer => matches!(kind, 1 | 4 | 6 | 9),
            Sender::Host => matches!(kind, 2 | 3 | 5 | 6 | 7 | 8 | 9),
        }
}

/// Why a frame could not be encoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EncodeError {
    /// A field is beyond its limit.
    #[error("cannot encode {message}: {what}")]
    Limit {
        /// The message kind.
        message: &'static str,
        /// What is too large.
        what: String,
    },
    /// postcard failed (does not happen for these types; kept, not unwrapped).
    #[error("cannot encode {message}: {detail}")]
    Serialize {
        /// The message kind.
        message: &'static str,
        /// postcard's error.
        detail: String,
    },
}

/// Why a frame could not be decoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// The length prefix exceeds [`MAX_FRAME_BYTES`].
    #[error("frame of {len} bytes exceeds the limit of {MAX_FRAME_BYTES}")]
    TooLarge {
        /// The announced length.
        len: usize,
    },
    /// The body is shorter than the envelope (2 bytes).
    #[error("frame body of {len} bytes is shorter than the 2-byte envelope")]
    Short {
        /// Its length.
        len: usize,
    },
    /// The envelope names another protocol version.
    #[error("frame has protocol version {got}, the connection speaks {expected}")]
    Version {
        /// In the frame.
        got: u8,
        /// Negotiated.
        expected: u16,
    },
    /// The kind is not allowed from this sender in this version.
    #[error("message kind {kind} ({name}) is not allowed from the {sender:?} in protocol version {version}")]
    Kind {
        /// The kind byte.
        kind: u8,
        /// Its name.
        name: &'static str,
        /// Who sent it.
        sender: Sender,
        /// The version.
        version: u16,
    },
    /// The fields did not parse.
    #[error("malformed {message}: {detail}")]
    Malformed {
        /// The message kind.
        message: &'static str,
        /// postcard's error.
        detail: String,
    },
    /// Bytes left over after the fields.
    #[error("{message} has {extra} bytes after its last field")]
    Trailing {
        /// The message kind.
        message: &'static str,
        /// How many.
        extra: usize,
    },
    /// A field broke its limit.
    #[error("{message}: {what}")]
    Limit {
        /// The message kind.
        message: &'static str,
        /// What.
        what: String,
    },
}

/// Checks the limits of a message's strings and lists; the text names the field.
fn check_limits(m: &Message) -> Result<(), String> {
    let name = |field: &str, s: &str| {
        if s.len() > MAX_NAME_BYTES {
            Err(format!("{field} is {} bytes, over the limit of {MAX_NAME_BYTES}", s.len()))
        } else {
            Ok(())
        }
    };
    let reason = |s: &str| {
        if s.len() > MAX_REASON_BYTES {
            Err(format!("reason is {} bytes, over the limit of {MAX_REASON_BYTES}", s.len()))
        } else {
            Ok(())
        }
    };
    let targets = |t: &[String]| {
        if t.len() > MAX_TARGETS {
            return Err(format!("{} targets, over the limit of {MAX_TARGETS}", t.len()));
        }
        t.iter().try_for_each(|s| name("target", s))
    };
    let roster = |r: &[RosterEntry]| {
        if r.len() > MAX_ROSTER {
            return Err(format!("{} roster entries, over the limit of {MAX_ROSTER}", r.len()));
        }
        r.iter().try_for_each(|e| {
            name("peer_name", &e.peer_name)?;
            targets(&e.targets)
        })
    };
    match m {
        Message::Hello(h) => {
            name("room", &h.room)?;
            name("peer_name", &h.peer_name)?;
            targets(&h.targets)
        }
        Message::Welcome(w) => {
            name("room", &w.room)?;
            roster(&w.roster)
        }
        Message::Reject(r) => reason(&r.reason),
        Message::ClockPing(_) | Message::ClockPong(_) => Ok(()),
        Message::SampleBatch(b) => {
            name("target", &b.target)?;
            if b.samples.len() > MAX_BATCH_SAMPLES * crate::codec::SAMPLE_BYTES {
                return Err(format!("{} sample bytes, over the limit of {MAX_BATCH_SAMPLES} samples", b.samples.len()));
            }
            Ok(())
        }
        Message::BatchRejected(r) => reason(&r.reason),
        Message::Roster(r) => {
            if r.left.len() > MAX_ROSTER {
                return Err(format!("{} departures, over the limit of {MAX_ROSTER}", r.left.len()));
            }
            roster(&r.joined)
        }
        Message::Bye(b) => reason(&b.reason),
    }
}

/// Encodes `m` as one frame (length prefix, envelope, fields).
pub fn encode_frame(version: u16, m: &Message) -> Result<Vec<u8>, EncodeError> {
    let message = m.name();
    check_limits(m).map_err(|what| EncodeError::Limit { message, what })?;
    let mut out = vec![0u8; 6];
    out[4] = version as u8;
    out[5] = m.kind();
    let ser = |out: Vec<u8>| -> Result<Vec<u8>, EncodeError> {
        let r = match m {
            Message::Hello(x) => postcard::to_extend(x, out),
            Message::Welcome(x) => postcard::to_extend(x, out),
            Message::Reject(x) => postcard::to_extend(x, out),
            Message::ClockPing(x) => postcard::to_extend(x, out),
            Message::ClockPong(x) => postcard::to_extend(x, out),
            Message::SampleBatch(x) => postcard::to_extend(x, out),
            Message::BatchRejected(x) => postcard::to_extend(x, out),
            Message::Roster(x) => postcard::to_extend(x, out),
            Message::Bye(x) => postcard::to_extend(x, out),
        };
        r.map_err(|e| EncodeError::Serialize { message, detail: e.to_string() })
    };
    let mut out = ser(out)?;
    let body = out.len() - 4;
    if body > MAX_FRAME_BYTES {
        return Err(EncodeError::Limit { message, what: format!("frame of {body} bytes exceeds {MAX_FRAME_BYTES}") });
    }
    out[..4].copy_from_slice(&(body as u32).to_le_bytes());
    Ok(out)
}

/// Reads a length prefix; errors when it exceeds [`MAX_FRAME_BYTES`].
pub fn frame_len(prefix: [u8; 4]) -> Result<usize, DecodeError> {
    let len = u32::from_le_bytes(prefix) as usize;
    if len > MAX_FRAME_BYTES {
        return Err(DecodeError::TooLarge { len });
    }
    Ok(len)
}

fn fields<T: DeserializeOwned>(message: &'static str, bytes: &[u8]) -> Result<T, DecodeError> {
    let (v, rest) = postcard::take_from_bytes::<T>(bytes).map_err(|e| DecodeError::Malformed { message, detail: e.to_string() })?;
    if !rest.is_empty() {
        return Err(DecodeError::Trailing { message, extra: rest.len() });
    }
    Ok(v)
}

/// Decodes one frame body (without the length prefix) sent by `sender` on
/// a connection speaking `version`.
pub fn decode_body(body: &[u8], version: u16, sender: Sender) -> Result<Message, DecodeError> {
    if body.len() > MAX_FRAME_BYTES {
        return Err(DecodeError::TooLarge { len: body.len() });
    }
    if body.len() < 2 {
        return Err(DecodeError::Short { len: body.len() });
    }
    if body[0] as u16 != version {
        return Err(DecodeError::Version { got: body[0], expected: version });
    }
    let kind = body[1];
    if !allowed(version, kind, sender) {
        return Err(DecodeError::Kind { kind, name: kind_name(kind), sender, version });
    }
    let f = &body[2..];
    let name = kind_name(kind);
    let m = match kind {
        1 => Message::Hello(fields(name, f)?),
        2 => Message::Welcome(fields(name, f)?),
        3 => Message::Reject(fields(name, f)?),
        4 => Message::ClockPing(fields(name, f)?),
        5 => Message::ClockPong(fields(name, f)?),
        6 => Message::SampleBatch(fields(name, f)?),
        7 => Message::BatchRejected(fields(name, f)?),
        8 => Message::Roster(fields(name, f)?),
        9 => Message::Bye(fields(name, f)?),
        _ => return Err(DecodeError::Kind { kind, name, sender, version }),
    };
    check_limits(&m).map_err(|what| DecodeError::Limit { message: name, what })?;
    Ok(m)
}

/// Decodes a whole frame (length prefix included), which must be exactly one frame.
pub fn decode_frame(frame: &[u8], version: u16, sender: Sender) -> Result<Message, DecodeError> {
    if frame.len() < 4 {
        return Err(DecodeError::Short { len: frame.len() });
    }
    let len = frame_len([frame[0], frame[1], frame[2], frame[3]])?;
    let body = &frame[4..];
    if body.len() != len {
        return Err(DecodeError::Malformed { message: "frame", detail: format!("length prefix {len} but {} body bytes", body.len()) });
    }
    decode_body(body, version, sender)
}
