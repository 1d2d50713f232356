//! MAVLink 1 and 2 frames to and from byte slices.
//!
//! A UDP datagram may hold several frames (the simulator link packs a whole lockstep frame into
//! one datagram). [`Decoder::decode`] walks a datagram, validates each frame's length and CRC,
//! and hands back the frames it could read; what it could not read is counted in
//! [`DecodeStats`], never propagated. A frame whose CRC is good but whose payload the dialect
//! cannot represent (an unknown enum value, say) is still returned, with its raw payload, so
//! that the vehicle can answer it (COMMAND_ACK UNSUPPORTED) instead of dropping it silently.
//!
//! Two dialects are read: `common` (every ground-station and HIL message) and our own
//! [`crate::sitl`] (ids 53000-53099, the simulator link's range scans), which comes back in
//! [`Frame::sitl`] with `message` an error naming it.

use mavlink::{calculate_crc, MavHeader, MavlinkVersion, Message};

use crate::{sitl, MavMessage};

const STX_V1: u8 = 0xFE;
const STX_V2: u8 = 0xFD;
const V1_HEADER: usize = 6;
const V2_HEADER: usize = 10;
const SIGNATURE_LEN: usize = 13;
const IFLAG_SIGNED: u8 = 0x01;

/// One frame read from a datagram.
#[derive(Debug, Clone)]
pub struct Frame<'a> {
    pub version: MavlinkVersion,
    pub header: MavHeader,
    pub message_id: u32,
    /// The payload as sent (MAVLink 2 may have truncated trailing zeros).
    pub payload: &'a [u8],
    /// The whole frame including STX, CRC and signature, for signature checks.
    pub raw: &'a [u8],
    pub signed: bool,
    /// The decoded message, or why the dialect could not represent it.
    pub message: Result<MavMessage, String>,
    /// A message of our own [`crate::sitl`] dialect (then `message` is an error).
    pub sitl: Option<sitl::MavMessage>,
}

/// Counters of what the decoder skipped.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct DecodeStats {
    pub frames: u64,
    pub bad_crc: u64,
    pub truncated: u64,
    pub unknown_id: u64,
    pub undecodable_payload: u64,
    /// Bytes that were not part of any frame (noise between frames).
    pub junk_bytes: u64,
}

/// The length of the front of a byte stream (TCP) that holds only whole frames: it ends
/// before the first frame whose bytes have not all come. Bytes before a start marker are
/// included (the decoder counts them as junk). A stream is reliable, so a frame's length
/// byte is trusted here; [`Decoder::decode`] still checks each CRC.
pub fn complete_prefix(buf: &[u8]) -> usize {
    let mut i = 0;
    while i < buf.len() {
        let b = &buf[i..];
        let total = match b[0] {
            STX_V2 if b.len() >= 3 => {
                let signed = b[2] & IFLAG_SIGNED != 0;
                V2_HEADER + usize::from(b[1]) + 2 + if signed { SIGNATURE_LEN } else { 0 }
            }
            STX_V1 if b.len() >= 2 => V1_HEADER + usize::from(b[1]) + 2,
            STX_V2 | STX_V1 => return i,
            _ => {
                i += 1;
                continue;
            }
        };
        if b.len() < total {
            return i;
        }
        i += total;
    }
    i
}

/// Stateless datagram decoder with counters.
#[derive(Debug, Default)]
pub struct Decoder {
    pub stats: DecodeStats,
}

impl Decoder {
    pub fn new() -> Self {
        Self::default()
    }

    /// Decodes every valid frame in `buf`, calling `f` for each.
    pub fn decode<'a>(&mut self, buf: &'a [u8], mut f: impl FnMut(Frame<'a>)) {
        let mut i = 0;
        while i < buf.len() {
            match buf[i] {
                STX_V2 | STX_V1 => match self.frame_at(&buf[i..]) {
                    Ok((frame, len)) => {
                        self.stats.frames += 1;
                        if frame.message.is_err() && frame.sitl.is_none() {
                            self.stats.undecodable_payload += 1;
                        }
                        f(frame);
                        i += len;
                    }
                    Err(Skip::Truncated) => {
                        self.stats.truncated += 1;
                        return;
                    }
                    Err(Skip::BadCrc) => {
                        self.stats.bad_crc += 1;
                        i += 1;
                    }
                    Err(Skip::UnknownId(len)) => {
                        self.stats.unknown_id += 1;
                        i += len;
                    }
                },
                _ => {
                    self.stats.junk_bytes += 1;
                    i += 1;
                }
            }
        }
    }

    fn frame_at<'a>(&self, b: &'a [u8]) -> Result<(Frame<'a>, usize), Skip> {
        let v2 = b[0] == STX_V2;
        let header_len = if v2 { V2_HEADER } else { V1_HEADER };
        if b.len() < header_len + 2 {
            return Err(Skip::Truncated);
        }
        let payload_len = usize::from(b[1]);
        let (signed, message_id, header) = if v2 {
            let incompat = b[2];
            (
                incompat & IFLAG_SIGNED != 0,
                u32::from_le_bytes([b[7], b[8], b[9], 0]),
                MavHeader {
                    sequence: b[4],
                    system_id: u32::from(b[5]),
                    component_id: b[6],
                },
            )
        } else {
            (
                false,
                u32::from(b[5]),
                MavHeader {
                    sequence: b[2],
                    system_id: u32::from(b[3]),
                    component_id: b[4],
                },
            )
        };
        let crc_end = header_len + payload_len + 2;
        let total = crc_end + if signed { SIGNATURE_LEN } else { 0 };
        if b.len() < total {
            return Err(Skip::Truncated);
        }
        let ours = MavMessage::default_message_from_id(message_id).is_none()
            && sitl::MavMessage::default_message_from_id(message_id).is_some();
        let extra = if ours {
            sitl::MavMessage::extra_crc(message_id)
        } else {
            MavMessage::extra_crc(message_id)
        };
        let known = ours || extra != 0 || MavMessage::default_message_from_id(message_id).is_some();
        let crc = calculate_crc(&b[1..header_len + payload_len], extra);
        let wire_crc = u16::from_le_bytes([b[crc_end - 2], b[crc_end - 1]]);
        if crc != wire_crc {
            return Err(if known {
                Skip::BadCrc
            } else {
                Skip::UnknownId(total)
            });
        }
        if !known {
            return Err(Skip::UnknownId(total));
        }
        let version = if v2 {
            MavlinkVersion::V2
        } else {
            MavlinkVersion::V1
        };
        let payload = &b[header_len..header_len + payload_len];
        let (message, sitl) = if ours {
            match sitl::MavMessage::parse(version, message_id, payload) {
                Ok(m) => (Err("a message of the sitl dialect".to_string()), Some(m)),
                Err(e) => (Err(e.to_string()), None),
            }
        } else {
            (
                MavMessage::parse(version, message_id, payload).map_err(|e| e.to_string()),
                None,
            )
        };
        Ok((
            Frame {
                version,
                header,
                message_id,
                payload,
                raw: &b[..total],
                signed,
                message,
                sitl,
            },
            total,
        ))
    }
}

enum Skip {
    Truncated,
    BadCrc,
    UnknownId(usize),
}

/// Appends one unsigned frame of `msg` (of either dialect) to `out`.
pub fn encode<M: Message>(version: MavlinkVersion, header: MavHeader, msg: &M, out: &mut Vec<u8>) {
    match version {
        MavlinkVersion::V2 => {
            let mut raw = mavlink::MAVLinkV2MessageRaw::new();
            raw.serialize_message(header, msg);
            out.extend_from_slice(raw.raw_bytes());
        }
        MavlinkVersion::V1 => {
            let mut raw = mavlink::MAVLinkV1MessageRaw::new();
            raw.serialize_message(header, msg);
            out.extend_from_slice(raw.raw_bytes());
        }
    }
}

/// Appends one unsigned MAVLink 2 frame with a raw payload to `out`: for answers whose fields
/// the dialect cannot represent (a COMMAND_ACK naming an unknown MAV_CMD). Trailing zero bytes
/// are truncated as MAVLink 2 requires; `None` if the dialect has no CRC_EXTRA for the id.
pub fn encode_raw_v2(
    header: MavHeader,
    message_id: u32,
    payload: &[u8],
    out: &mut Vec<u8>,
) -> Option<()> {
    MavMessage::default_message_from_id(message_id)?;
    let extra = MavMessage::extra_crc(message_id);
    let mut len = payload.len().min(255);
    while len > 1 && payload[len - 1] == 0 {
        len -= 1;
    }
    let start = out.len();
    let id = message_id.to_le_bytes();
    out.extend_from_slice(&[
        STX_V2,
        len as u8,
        0,
        0,
        header.sequence,
        header.system_id as u8,
        header.component_id,
        id[0],
        id[1],
        id[2],
    ]);
    out.extend_from_slice(&payload[..len]);
    let crc = calculate_crc(&out[start + 1..], extra);
    out.extend_from_slice(&crc.to_le_bytes());
    Some(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::{HEARTBEAT_DATA, SYSTEM_TIME_DATA};

    #[test]
    fn a_raw_command_ack_for_an_unknown_command_decodes_with_its_id() {
        // COMMAND_ACK (77): command 31999 (not in the dialect), result UNSUPPORTED (3).
        let mut payload = [0u8; 10];
        payload[..2].copy_from_slice(&31999u16.to_le_bytes());
        payload[2] = 3;
        payload[8] = 255;
        let mut out = Vec::new();
        encode_raw_v2(header(), 77, &payload, &mut out).unwrap();
        let mut frames = Vec::new();
        let mut d = Decoder::new();
        d.decode(&out, |f| {
            frames.push((f.message_id, f.payload.to_vec(), f.message.is_ok()))
        });
        assert_eq!(d.stats.bad_crc, 0);
        assert_eq!(frames.len(), 1);
        let (id, p, _) = &frames[0];
        assert_eq!(*id, 77);
        assert_eq!(u16::from_le_bytes([p[0], p[1]]), 31999);
        assert_eq!(p[2], 3);
        assert!(encode_raw_v2(header(), 60_000, &payload, &mut out).is_none());
    }

    fn hb() -> MavMessage {
        MavMessage::HEARTBEAT(HEARTBEAT_DATA::default())
    }

    fn header() -> MavHeader {
        MavHeader {
            system_id: 1,
            component_id: 1,
            sequence: 7,
        }
    }

    fn decode_all(d: &mut Decoder, buf: &[u8]) -> Vec<(u32, bool)> {
        let mut v = Vec::new();
        d.decode(buf, |f| v.push((f.message_id, f.message.is_ok())));
        v
    }

    #[test]
    fn several_frames_in_one_datagram_in_both_versions() {
        let mut buf = Vec::new();
        encode(MavlinkVersion::V2, header(), &hb(), &mut buf);
        encode(MavlinkVersion::V1, header(), &hb(), &mut buf);
        encode(
            MavlinkVersion::V2,
            header(),
            &MavMessage::SYSTEM_TIME(SYSTEM_TIME_DATA::default()),
            &mut buf,
        );
        let mut d = Decoder::new();
        assert_eq!(
            decode_all(&mut d, &buf),
            vec![(0, true), (0, true), (2, true)]
        );
        assert_eq!(d.stats.frames, 3);
    }

    #[test]
    fn corrupt_truncated_and_junk_bytes_are_counted_and_skipped() {
        let mut good = Vec::new();
        encode(MavlinkVersion::V2, header(), &hb(), &mut good);
        let mut bad = good.clone();
        let n = bad.len();
        bad[n - 3] ^= 0xFF; // payload byte: CRC no longer matches
        let mut buf = b"xyz".to_vec();
        buf.extend_from_slice(&bad);
        buf.extend_from_slice(&good);
        buf.extend_from_slice(&good[..good.len() - 4]); // truncated tail
        let mut d = Decoder::new();
        assert_eq!(decode_all(&mut d, &buf), vec![(0, true)]);
        assert_eq!(d.stats.bad_crc, 1);
        assert_eq!(d.stats.truncated, 1);
        assert!(d.stats.junk_bytes >= 3);
    }

    #[test]
    fn unknown_message_ids_are_counted() {
        let mut buf = Vec::new();
        encode(MavlinkVersion::V2, header(), &hb(), &mut buf);
        // Rewrite the message id to one no dialect defines (0xFFFFFE).
        buf[7] = 0xFE;
        buf[8] = 0xFF;
        buf[9] = 0xFF;
        let mut good = Vec::new();
        encode(MavlinkVersion::V2, header(), &hb(), &mut good);
        buf.extend_from_slice(&good);
        let mut d = Decoder::new();
        assert_eq!(decode_all(&mut d, &buf), vec![(0, true)]);
        assert_eq!(d.stats.unknown_id, 1);
    }

    #[test]
    fn a_sitl_dialect_frame_round_trips_beside_common_ones() {
        let mut row = sitl::RANGE_SCAN_DATA {
            time_usec: 1_234_567,
            elevation: -0.25,
            azimuth_start: -3.1,
            azimuth_increment: 0.087,
            max_range: 5.0,
            row: 3,
            rows: 19,
            count: 72,
            ..Default::default()
        };
        row.ranges[0] = 1500;
        row.ranges[71] = u16::MAX;
        let mut buf = Vec::new();
        encode(MavlinkVersion::V2, header(), &hb(), &mut buf);
        encode(
            MavlinkVersion::V2,
            header(),
            &sitl::MavMessage::RANGE_SCAN(row.clone()),
            &mut buf,
        );
        let mut d = Decoder::new();
        let mut got = Vec::new();
        d.decode(&buf, |f| {
            got.push((f.message_id, f.message.is_ok(), f.sitl))
        });
        assert_eq!(d.stats.frames, 2);
        assert_eq!(d.stats.undecodable_payload, 0);
        assert_eq!(d.stats.unknown_id, 0);
        assert_eq!(got[0].0, 0);
        assert!(got[0].1);
        assert_eq!(got[1].0, 53000);
        assert!(!got[1].1);
        assert_eq!(got[1].2, Some(sitl::MavMessage::RANGE_SCAN(row)));
    }

    #[test]
    fn header_fields_survive() {
        let mut buf = Vec::new();
        encode(MavlinkVersion::V2, header(), &hb(), &mut buf);
        let mut d = Decoder::new();
        let mut seen = None;
        d.decode(&buf, |f| seen = Some(f.header));
        assert_eq!(seen, Some(header()));
    }

    #[test]
    fn a_stream_prefix_holds_whole_frames_only() {
        let mut bytes = vec![0x00, 0x11];
        let hb = MavMessage::HEARTBEAT(crate::common::HEARTBEAT_DATA::default());
        encode(MavlinkVersion::V2, MavHeader::default(), &hb, &mut bytes);
        let one = bytes.len();
        encode(MavlinkVersion::V1, MavHeader::default(), &hb, &mut bytes);
        let two = bytes.len();
        assert_eq!(complete_prefix(&bytes), two);
        for cut in one..two {
            assert_eq!(complete_prefix(&bytes[..cut]), one, "cut at {cut}");
        }
        for cut in 2..one {
            assert_eq!(complete_prefix(&bytes[..cut]), 2, "cut at {cut}");
        }
        assert_eq!(complete_prefix(&[]), 0);
    }
}
