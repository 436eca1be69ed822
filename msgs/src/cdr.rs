//! ROS 2 CDR payloads: a 4-byte encapsulation header, then plain CDR (XCDR1) of the message.
//!
//! Alignment counts from the end of the header, as Fast CDR and rclpy do. We write
//! little-endian (`00 01 00 00`) and read either byte order. rclpy pads the payload of a
//! fixed-size message to a multiple of 4 with uninitialised bytes; we accept up to 3 such
//! trailing bytes and reject more, since a longer tail means the bytes are not this type.
use byteorder::{BigEndian, LittleEndian};
use serde::{de::DeserializeOwned, Deserialize, Serialize};

/// The encapsulation header of a little-endian plain-CDR payload.
pub const CDR_LE_HEADER: [u8; 4] = [0x00, 0x01, 0x00, 0x00];
/// Length of the encapsulation header.
pub const HEADER_LEN: usize = 4;

/// Why a CDR payload could not be encoded or decoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum CdrError {
    /// Fewer than 4 bytes: not even an encapsulation header.
    #[error("CDR payload of {len} bytes is shorter than the 4-byte encapsulation header")]
    TooShort {
        /// Bytes available.
        len: usize,
    },
    /// The encapsulation identifier is not plain CDR (`00 00` BE or `00 01` LE).
    #[error("unsupported CDR encapsulation {0:02x} {1:02x} (expected 00 01 for CDR_LE or 00 00 for CDR_BE)")]
    Encapsulation(u8, u8),
    /// The body does not decode as the requested type (truncated, bad bool, bad UTF-8, ...).
    #[error("{type_name}: malformed CDR: {detail}")]
    Malformed {
        /// ROS type being decoded.
        type_name: &'static str,
        /// What the decoder reported.
        detail: String,
    },
    /// The body decoded but left more than alignment padding unread.
    #[error("{type_name}: {extra} bytes left after the message (at most 3 bytes of padding are allowed)")]
    TrailingBytes {
        /// ROS type being decoded.
        type_name: &'static str,
        /// Unread bytes.
        extra: usize,
    },
    /// Serialization failed (a sequence longer than u32::MAX, for instance).
    #[error("{type_name}: cannot encode: {detail}")]
    Encode {
        /// ROS type being encoded.
        type_name: &'static str,
        /// What the encoder reported.
        detail: String,
    },
}

/// Encodes `msg` as a full little-endian payload, header included.
pub fn encode<T: Serialize>(type_name: &'static str, msg: &T) -> Result<Vec<u8>, CdrError> {
    let mut out = Vec::new();
    encode_into(type_name, msg, &mut out)?;
    Ok(out)
}

/// Encodes `msg` into `out` (cleared first), so a caller can reuse one buffer per topic.
pub fn encode_into<T: Serialize>(
    type_name: &'static str,
    msg: &T,
    out: &mut Vec<u8>,
) -> Result<(), CdrError> {
    out.clear();
    out.extend_from_slice(&CDR_LE_HEADER);
    cdr_encoding::to_writer::<T, LittleEndian, _>(&mut *out, msg).map_err(|e| CdrError::Encode {
        type_name,
        detail: e.to_string(),
    })
}

/// Decodes a full payload (header included) into an owned message.
pub fn decode<T: DeserializeOwned>(type_name: &'static str, payload: &[u8]) -> Result<T, CdrError> {
    decode_borrowed(type_name, payload)
}

/// Decodes a full payload into a message that may borrow from it (e.g. `&[u8]` fields).
pub fn decode_borrowed<'de, T: Deserialize<'de>>(
    type_name: &'static str,
    payload: &'de [u8],
) -> Result<T, CdrError> {
    if payload.len() < HEADER_LEN {
        return Err(CdrError::TooShort { len: payload.len() });
    }
    let body = &payload[HEADER_LEN..];
    let result = match (payload[0], payload[1]) {
        (0x00, 0x01) => cdr_encoding::from_bytes::<T, LittleEndian>(body),
        (0x00, 0x00) => cdr_encoding::from_bytes::<T, BigEndian>(body),
        (a, b) => return Err(CdrError::Encapsulation(a, b)),
    };
    let (msg, consumed) = result.map_err(|e| CdrError::Malformed {
        type_name,
        detail: e.to_string(),
    })?;
    let extra = body.len().saturating_sub(consumed);
    if extra > 3 {
        return Err(CdrError::TrailingBytes { type_name, extra });
    }
    Ok(msg)
}
