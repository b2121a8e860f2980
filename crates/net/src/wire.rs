//! The wire format of a message between the plant and agent processes (docs/net.md).
//!
//! One [`Envelope`] per message, encoded by hand, little-endian:
//!
//! | field    | bytes                 |
//! | -------- | --------------------- |
//! | magic    | `b"FM"`               |
//! | version  | u8 ([`FORMAT_VERSION`]) |
//! | from     | u16 length + UTF-8    |
//! | to       | u16 length + UTF-8    |
//! | topic    | u16 length + UTF-8    |
//! | period   | u64 (control period index k; t = k · T_c) |
//! | round    | u16 (0: the decision's; r + 1: exchange round r) |
//! | payload  | u32 length + bytes    |
//!
//! Payloads are the bus's own (little-endian f64s, [`agents::bus::encode_values`]), so a number
//! crosses the wire bit for bit — which a text format would not promise without care — and the
//! header costs 23 bytes plus the three names.

use serde::{Deserialize, Serialize};

/// The format's version; a reader refuses any other. 2: a command's payload begins with the
/// number of phases its agent went without some of the others' messages (docs/net.md).
pub const FORMAT_VERSION: u8 = 2;
const MAGIC: &[u8; 2] = b"FM";

/// One message on the wire.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Envelope {
    pub from: String,
    pub to: String,
    pub topic: String,
    /// The control period it belongs to (k; its time is k · T_c).
    pub period: u64,
    /// The phase of the period it belongs to: 0 the decision (and the protocol's own
    /// messages), r + 1 the exchange round r.
    pub round: u16,
    pub payload: Vec<u8>,
}

/// Bytes that are not an [`Envelope`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WireError {
    #[error("not a fluidmas message (no magic bytes)")]
    Magic,
    #[error("message format version {0}, this build reads version {FORMAT_VERSION}")]
    Version(u8),
    #[error("message cut short at byte {0}")]
    Short(usize),
    #[error("field '{0}' is not UTF-8")]
    Text(&'static str),
    #[error("{0} bytes after the end of the message")]
    Trailing(usize),
    #[error("field '{field}' is {len} bytes, more than its length prefix holds")]
    TooLong { field: &'static str, len: usize },
}

impl Envelope {
    /// The envelope as bytes (see the module's table).
    pub fn encode(&self) -> Result<Vec<u8>, WireError> {
        let mut out = Vec::with_capacity(23 + self.from.len() + self.to.len() + self.topic.len() + self.payload.len());
        out.extend_from_slice(MAGIC);
        out.push(FORMAT_VERSION);
        for (field, text) in [("from", &self.from), ("to", &self.to), ("topic", &self.topic)] {
            let len = u16::try_from(text.len()).map_err(|_| WireError::TooLong { field, len: text.len() })?;
            out.extend_from_slice(&len.to_le_bytes());
            out.extend_from_slice(text.as_bytes());
        }
        out.extend_from_slice(&self.period.to_le_bytes());
        out.extend_from_slice(&self.round.to_le_bytes());
        let len = u32::try_from(self.payload.len())
            .map_err(|_| WireError::TooLong { field: "payload", len: self.payload.len() })?;
        out.extend_from_slice(&len.to_le_bytes());
        out.extend_from_slice(&self.payload);
        Ok(out)
    }

    /// The envelope in `bytes`.
    pub fn decode(bytes: &[u8]) -> Result<Self, WireError> {
        let mut r = Reader { bytes, at: 0 };
        if r.take(2)? != MAGIC {
            return Err(WireError::Magic);
        }
        let version = r.take(1)?[0];
        if version != FORMAT_VERSION {
            return Err(WireError::Version(version));
        }
        let from = r.text("from")?;
        let to = r.text("to")?;
        let topic = r.text("topic")?;
        let period = u64::from_le_bytes(r.array()?);
        let round = u16::from_le_bytes(r.array()?);
        let len = u32::from_le_bytes(r.array()?) as usize;
        let payload = r.take(len)?.to_vec();
        match bytes.len() - r.at {
            0 => Ok(Envelope { from, to, topic, period, round, payload }),
            n => Err(WireError::Trailing(n)),
        }
    }
}

struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], WireError> {
        let end =
            self.at.checked_add(n).filter(|&e| e <= self.bytes.len()).ok_or(WireError::Short(self.bytes.len()))?;
        let slice = &self.bytes[self.at..end];
        self.at = end;
        Ok(slice)
    }

    fn array<const N: usize>(&mut self) -> Result<[u8; N], WireError> {
        let mut a = [0; N];
        a.copy_from_slice(self.take(N)?);
        Ok(a)
    }

    fn text(&mut self, field: &'static str) -> Result<String, WireError> {
        let len = u16::from_le_bytes(self.array()?) as usize;
        String::from_utf8(self.take(len)?.to_vec()).map_err(|_| WireError::Text(field))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Envelope {
        Envelope {
            from: "pump1".into(),
            to: "valve4".into(),
            topic: "plan".into(),
            period: 1234,
            round: 2,
            payload: agents::bus::encode_values(&[0.1, -2.5e-300, f64::MAX]),
        }
    }

    #[test]
    fn an_envelope_survives_the_wire_bit_for_bit() {
        let bytes = sample().encode().unwrap();
        assert_eq!(bytes.len(), 23 + 5 + 6 + 4 + 24, "header 23 bytes + names + payload");
        let back = Envelope::decode(&bytes).unwrap();
        assert_eq!(back, sample());
        assert_eq!(agents::bus::decode_values(&back.payload).unwrap()[1].to_bits(), (-2.5e-300f64).to_bits());
    }

    #[test]
    fn a_foreign_version_a_short_or_a_long_message_is_refused() {
        let bytes = sample().encode().unwrap();
        let mut other = bytes.clone();
        other[2] = 1;
        assert_eq!(Envelope::decode(&other), Err(WireError::Version(1)));
        assert!(matches!(Envelope::decode(&bytes[..bytes.len() - 1]), Err(WireError::Short(_))));
        let mut long = bytes.clone();
        long.push(0);
        assert_eq!(Envelope::decode(&long), Err(WireError::Trailing(1)));
        assert_eq!(Envelope::decode(b"{}"), Err(WireError::Magic));
        let mut bad = sample();
        bad.topic = "x".repeat(70_000);
        assert!(matches!(bad.encode(), Err(WireError::TooLong { field: "topic", .. })));
    }
}
