//! MAVLink 2 message signing (<https://mavlink.io/en/guide/message_signing.html>), pure: the
//! caller gives the clock.
//!
//! A signed frame sets incompatibility flag 0x01 (so its CRC covers that), and carries 13 bytes
//! after the CRC: the link id, a 48-bit timestamp (10 us units since 2015-01-01 00:00 UTC) and
//! the first 6 bytes of SHA-256(secret key, the frame from its start marker to its CRC, link
//! id, timestamp). [`Signer::sign`] turns a frame [`crate::codec::encode`] wrote into that;
//! [`Verifier::check`] checks one as [`crate::codec::Decoder`] read it, with the spec's replay
//! protection: per stream (link id, system, component) a timestamp must grow, and a new stream
//! may not start more than a minute behind the newest timestamp seen.
//!
//! The hash is the `sha2` crate's (what rust-mavlink's own signing uses).

use sha2::{Digest, Sha256};

use crate::codec::Frame;

/// 10 us units between the Unix epoch and 2015-01-01 00:00 UTC.
const EPOCH_2015_10US: u64 = 1_420_070_400 * 100_000;
/// A new stream may start at most this far behind the newest timestamp (one minute).
const NEW_STREAM_WINDOW_10US: u64 = 60 * 100_000;
const SIGNATURE_LEN: usize = 13;
const IFLAG_SIGNED: u8 = 0x01;

/// The signing timestamp of a Unix time in microseconds.
pub fn timestamp_from_unix_us(unix_us: u64) -> u64 {
    (unix_us / 10).saturating_sub(EPOCH_2015_10US) & 0xFFFF_FFFF_FFFF
}

fn signature(key: &[u8; 32], signed_part: &[u8]) -> [u8; 6] {
    let mut h = Sha256::new();
    h.update(key);
    h.update(signed_part);
    let d = h.finalize();
    [d[0], d[1], d[2], d[3], d[4], d[5]]
}

/// Signs outgoing frames with one key.
#[derive(Debug, Clone)]
pub struct Signer {
    key: [u8; 32],
    /// The last timestamp used: each frame's is later (the spec: strictly increasing).
    last: u64,
}

impl Signer {
    pub fn new(key: [u8; 32], initial_timestamp: u64) -> Self {
        Self {
            key,
            last: initial_timestamp,
        }
    }

    pub fn key(&self) -> &[u8; 32] {
        &self.key
    }

    /// Signs the unsigned MAVLink 2 frame at `frame[start..]` in place (flag, CRC, the 13
    /// signature bytes appended), on link `link_id`, at `now` (a signing timestamp). `extra`
    /// is the message's CRC_EXTRA. A MAVLink 1 or already signed frame is left as it is.
    pub fn sign(&mut self, frame: &mut Vec<u8>, start: usize, extra: u8, link_id: u8, now: u64) {
        let f = &frame[start..];
        if f.len() < 12 || f[0] != 0xFD || f[2] & IFLAG_SIGNED != 0 {
            return;
        }
        let end = start + 10 + usize::from(f[1]);
        frame.truncate(end + 2);
        frame[start + 2] |= IFLAG_SIGNED;
        let crc = mavlink::calculate_crc(&frame[start + 1..end], extra);
        frame[end..end + 2].copy_from_slice(&crc.to_le_bytes());
        self.last = now.max(self.last + 1);
        frame.push(link_id);
        frame.extend_from_slice(&self.last.to_le_bytes()[..6]);
        let sig = signature(&self.key, &frame[start..]);
        frame.extend_from_slice(&sig);
    }
}

/// Why a frame did not pass.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Rejection {
    /// Not signed (MAVLink 1, or 2 without the flag).
    Unsigned,
    /// Signed with another key (or altered).
    BadSignature,
    /// A timestamp not after its stream's last, or a new stream over a minute old: a replay.
    Replayed,
}

/// Checks incoming frames against one key, with replay protection.
#[derive(Debug, Clone)]
pub struct Verifier {
    key: [u8; 32],
    streams: std::collections::HashMap<(u8, u8, u8), u64>,
    newest: u64,
}

impl Verifier {
    pub fn new(key: [u8; 32]) -> Self {
        Self {
            key,
            streams: std::collections::HashMap::new(),
            newest: 0,
        }
    }

    /// Checks `frame` at `now` (a signing timestamp: the newest a new stream is measured
    /// against is at least that).
    pub fn check(&mut self, frame: &Frame<'_>, now: u64) -> Result<(), Rejection> {
        let raw = frame.raw;
        if !frame.signed || raw.len() < SIGNATURE_LEN + 12 {
            return Err(Rejection::Unsigned);
        }
        let sig_at = raw.len() - SIGNATURE_LEN;
        let link_id = raw[sig_at];
        let mut ts = [0u8; 8];
        ts[..6].copy_from_slice(&raw[sig_at + 1..sig_at + 7]);
        let ts = u64::from_le_bytes(ts);
        if signature(&self.key, &raw[..sig_at + 7]) != raw[sig_at + 7..] {
            return Err(Rejection::BadSignature);
        }
        let stream = (
            link_id,
            frame.header.system_id as u8,
            frame.header.component_id,
        );
        self.newest = self.newest.max(now);
        match self.streams.get(&stream) {
            Some(&last) if ts <= last => return Err(Rejection::Replayed),
            None if ts + NEW_STREAM_WINDOW_10US < self.newest => return Err(Rejection::Replayed),
            _ => {}
        }
        self.streams.insert(stream, ts);
        self.newest = self.newest.max(ts);
        Ok(())
    }
}

/// Parses a key written as 64 hex digits (what the data directory stores).
pub fn parse_key_hex(s: &str) -> Option<[u8; 32]> {
    let s = s.trim();
    if s.len() != 64 || !s.is_ascii() {
        return None;
    }
    let mut key = [0u8; 32];
    for (i, b) in key.iter_mut().enumerate() {
        *b = u8::from_str_radix(&s[2 * i..2 * i + 2], 16).ok()?;
    }
    Some(key)
}

pub fn key_hex(key: &[u8; 32]) -> String {
    key.iter().map(|b| format!("{b:02x}")).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec::{encode, Decoder};
    use crate::common::{COMMAND_LONG_DATA, HEARTBEAT_DATA};
    use crate::MavMessage;
    use mavlink::{MavHeader, MavlinkVersion, Message};

    const KEY: [u8; 32] = [7; 32];

    fn signed_frame(signer: &mut Signer, msg: &MavMessage, link: u8, now: u64) -> Vec<u8> {
        let mut buf = Vec::new();
        encode(MavlinkVersion::V2, MavHeader::default(), msg, &mut buf);
        signer.sign(
            &mut buf,
            0,
            MavMessage::extra_crc(msg.message_id()),
            link,
            now,
        );
        buf
    }

    fn check(v: &mut Verifier, bytes: &[u8], now: u64) -> Vec<Result<(), Rejection>> {
        let mut out = Vec::new();
        Decoder::new().decode(bytes, |f| {
            assert!(
                f.message.is_ok(),
                "the signed frame decodes: {:?}",
                f.message
            );
            out.push(v.check(&f, now));
        });
        out
    }

    #[test]
    fn a_signed_frame_decodes_and_verifies_once() {
        let mut s = Signer::new(KEY, 0);
        let hb = MavMessage::HEARTBEAT(HEARTBEAT_DATA::default());
        let now = timestamp_from_unix_us(1_798_070_400_000_000);
        let f = signed_frame(&mut s, &hb, 1, now);
        let mut v = Verifier::new(KEY);
        assert_eq!(check(&mut v, &f, now), vec![Ok(())]);
        // The same frame again is a replay; a later one of the stream passes.
        assert_eq!(check(&mut v, &f, now), vec![Err(Rejection::Replayed)]);
        let g = signed_frame(&mut s, &hb, 1, now);
        assert_eq!(check(&mut v, &g, now), vec![Ok(())]);
        // Another key: a bad signature; a changed byte likewise (its CRC fixed up or not).
        let mut other = Verifier::new([8; 32]);
        let h = signed_frame(&mut s, &hb, 1, now);
        assert_eq!(
            check(&mut other, &h, now),
            vec![Err(Rejection::BadSignature)]
        );
        let mut tampered = signed_frame(&mut s, &hb, 1, now);
        let at = tampered.len() - 1;
        tampered[at] ^= 1;
        assert_eq!(
            check(&mut v, &tampered, now),
            vec![Err(Rejection::BadSignature)]
        );
    }

    #[test]
    fn unsigned_and_stale_new_streams_are_rejected() {
        let mut v = Verifier::new(KEY);
        let mut buf = Vec::new();
        let cmd = MavMessage::COMMAND_LONG(COMMAND_LONG_DATA::default());
        encode(MavlinkVersion::V2, MavHeader::default(), &cmd, &mut buf);
        let now = timestamp_from_unix_us(1_798_070_400_000_000);
        assert_eq!(check(&mut v, &buf, now), vec![Err(Rejection::Unsigned)]);
        // A new stream stamped two minutes ago: a replay of a recorded session.
        let mut s = Signer::new(KEY, 0);
        let old = signed_frame(&mut s, &cmd, 3, now - 120 * 100_000);
        assert_eq!(check(&mut v, &old, now), vec![Err(Rejection::Replayed)]);
        // Timestamps only grow per signer, even when the clock does not.
        let a = signed_frame(&mut s, &cmd, 4, now);
        let b = signed_frame(&mut s, &cmd, 4, now);
        assert_eq!(check(&mut v, &a, now), vec![Ok(())]);
        assert_eq!(check(&mut v, &b, now), vec![Ok(())]);
    }

    #[test]
    fn keys_round_trip_as_hex() {
        let k: [u8; 32] = std::array::from_fn(|i| i as u8 * 7);
        assert_eq!(parse_key_hex(&key_hex(&k)), Some(k));
        assert_eq!(parse_key_hex("zz"), None);
        assert_eq!(parse_key_hex(&"g".repeat(64)), None);
        // 2015-01-01 is 0; the timestamp counts 10 us.
        assert_eq!(timestamp_from_unix_us(1_420_070_400_000_000), 0);
        assert_eq!(timestamp_from_unix_us(1_420_070_400_000_100), 10);
    }
}
