//! The attachment rmw_zenoh puts on every sample and requires on every sample it receives
//! (a subscriber drops a sample without one and logs "Unable to obtain attachment", rmw_zenoh
//! #479). 33 bytes in zenoh-ext's serializer layout (`attachment_helpers.cpp`): the sequence
//! number as i64 LE (from 1, per publisher), the source timestamp as i64 LE nanoseconds since
//! the Unix epoch, the varint length 16 (one byte, `0x10`), and the publisher's 16-byte GID.

/// Its length on the wire.
pub const LEN: usize = 33;

/// One sample's attachment.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Attachment {
    pub sequence: i64,
    pub source_timestamp_ns: i64,
    pub gid: [u8; 16],
}

impl Attachment {
    pub fn encode(&self) -> [u8; LEN] {
        let mut b = [0u8; LEN];
        b[0..8].copy_from_slice(&self.sequence.to_le_bytes());
        b[8..16].copy_from_slice(&self.source_timestamp_ns.to_le_bytes());
        b[16] = 16;
        b[17..].copy_from_slice(&self.gid);
        b
    }

    /// The attachment in `bytes`, or `None` if they are not one.
    pub fn decode(bytes: &[u8]) -> Option<Attachment> {
        if bytes.len() != LEN || bytes[16] != 16 {
            return None;
        }
        let i64_at = |k: usize| i64::from_le_bytes(bytes[k..k + 8].try_into().expect("8 bytes"));
        Some(Attachment {
            sequence: i64_at(0),
            source_timestamp_ns: i64_at(8),
            gid: bytes[17..].try_into().expect("16 bytes"),
        })
    }
}

/// A publisher's GID: unique per publisher, never checked by receivers. Ours are the session's
/// id (up to 16 bytes, hex) with the endpoint's id in the last 4 bytes.
pub fn gid(zid_hex: &str, endpoint: u32) -> [u8; 16] {
    let mut g = [0u8; 16];
    let bytes: Vec<u8> =
        (0..zid_hex.len() / 2).filter_map(|k| u8::from_str_radix(zid_hex.get(2 * k..2 * k + 2)?, 16).ok()).collect();
    for (d, s) in g.iter_mut().zip(bytes.iter().take(12)) {
        *d = *s;
    }
    g[12..].copy_from_slice(&endpoint.to_be_bytes());
    g
}

/// A publisher's sequence of attachments: numbered from 1.
#[derive(Clone, Debug)]
pub struct Sequence {
    gid: [u8; 16],
    next: i64,
}

impl Sequence {
    pub fn new(gid: [u8; 16]) -> Sequence {
        Sequence { gid, next: 1 }
    }

    /// The next sample's attachment, stamped `unix_ns`.
    pub fn next(&mut self, unix_ns: i64) -> [u8; LEN] {
        let a = Attachment { sequence: self.next, source_timestamp_ns: unix_ns, gid: self.gid };
        self.next += 1;
        a.encode()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ros2::tests::hex;

    /// Bytes made by an independent encoder (`tests/peer/make_ros2_fixtures.py`; the fixture's
    /// README says which).
    #[test]
    fn the_attachment_is_byte_for_byte_the_independent_encoders() {
        let gid: [u8; 16] = std::array::from_fn(|k| k as u8);
        let a = Attachment { sequence: 7, source_timestamp_ns: 1_765_000_000_123_456_789, gid };
        let fixture = hex(include_str!("fixtures/attachment.hex"));
        assert_eq!(a.encode().to_vec(), fixture);
        assert_eq!(Attachment::decode(&fixture), Some(a));
        assert_eq!(Attachment::decode(&fixture[..32]), None);
    }

    #[test]
    fn a_sequence_counts_from_one() {
        let mut s = Sequence::new(gid("0123456789abcdef0123456789abcdef", 3));
        let a = Attachment::decode(&s.next(5)).unwrap();
        let b = Attachment::decode(&s.next(6)).unwrap();
        assert_eq!((a.sequence, b.sequence, b.source_timestamp_ns), (1, 2, 6));
        assert_eq!(&a.gid[..4], &[0x01, 0x23, 0x45, 0x67]);
        assert_eq!(&a.gid[12..], &[0, 0, 0, 3]);
    }
}
