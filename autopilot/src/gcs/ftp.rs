//! MAVLink FTP (FILE_TRANSFER_PROTOCOL, 110) over a read-only tree, as MAVSDK's Ftp plugin and
//! QGroundControl use PX4's: ListDirectory, OpenFileRO, ReadFile, BurstReadFile,
//! TerminateSession, ResetSessions, CalcFileCRC32. Writing (create, write, remove, rename,
//! mkdir, truncate) is refused: the tree is the flight logs and the data directory, which the
//! vehicle owns.
//!
//! The payload (251 bytes): seq u16, session u8, opcode u8, size u8, req_opcode u8,
//! burst_complete u8, padding u8, offset u32, data[239]. A reply carries the request's seq + 1,
//! ACK (128) or NAK (129), and the request's opcode in req_opcode; a NAK's data[0] is the error.
//!
//! [`FtpService`] is pure over a [`FileTree`]; the node implements the tree on its directories.

use link::common::*;
use link::MavMessage;

use super::{Dest, LinkId};

/// Data bytes in one payload.
pub const DATA_LEN: usize = 239;
const HEADER_LEN: usize = 12;

pub mod op {
    pub const NONE: u8 = 0;
    pub const TERMINATE_SESSION: u8 = 1;
    pub const RESET_SESSIONS: u8 = 2;
    pub const LIST_DIRECTORY: u8 = 3;
    pub const OPEN_FILE_RO: u8 = 4;
    pub const READ_FILE: u8 = 5;
    pub const CALC_FILE_CRC32: u8 = 14;
    pub const BURST_READ_FILE: u8 = 15;
    pub const ACK: u8 = 128;
    pub const NAK: u8 = 129;
    /// The writing ones: refused on this read-only tree.
    pub const WRITING: [u8; 8] = [6, 7, 8, 9, 10, 11, 12, 13];
}

/// NAK error codes (data[0]).
pub mod err {
    pub const FAIL: u8 = 1;
    pub const INVALID_SESSION: u8 = 4;
    pub const NO_SESSIONS_AVAILABLE: u8 = 5;
    pub const EOF: u8 = 6;
    pub const UNKNOWN_COMMAND: u8 = 7;
    pub const FILE_PROTECTED: u8 = 9;
    pub const FILE_NOT_FOUND: u8 = 10;
}

/// A directory entry.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Entry {
    File { name: String, size: u32 },
    Dir { name: String },
}

/// The files served (read-only). Paths are '/'-separated from the root, e.g. `/logs/x.mcap`.
pub trait FileTree: Send {
    /// The entries of a directory, in a stable order; `None`: no such directory.
    fn list(&mut self, path: &str) -> Option<Vec<Entry>>;
    /// A file's size; `None`: no such file.
    fn size(&mut self, path: &str) -> Option<u32>;
    /// Reads from `path` at `offset` into `buf`: the bytes read (0 at the end).
    fn read(&mut self, path: &str, offset: u32, buf: &mut [u8]) -> std::io::Result<usize>;
}

/// No files.
#[derive(Debug, Default)]
pub struct NoFiles;

impl FileTree for NoFiles {
    fn list(&mut self, path: &str) -> Option<Vec<Entry>> {
        (path.trim_matches('/').is_empty()).then(Vec::new)
    }
    fn size(&mut self, _: &str) -> Option<u32> {
        None
    }
    fn read(&mut self, _: &str, _: u32, _: &mut [u8]) -> std::io::Result<usize> {
        Ok(0)
    }
}

/// Sessions open at once (PX4 has one; MAVSDK opens one at a time).
const SESSIONS: usize = 4;
/// Burst packets per tick (every 5 ms: about 1.9 MB/s at 239 bytes).
pub const BURST: usize = 40;

#[derive(Debug, Clone)]
struct Session {
    path: String,
    size: u32,
}

#[derive(Debug, Clone, Copy)]
struct Burst {
    link: LinkId,
    to: (u8, u8),
    session: u8,
    seq: u16,
    offset: u32,
    chunk: usize,
}

/// One decoded request.
#[derive(Debug, Clone, Copy)]
struct Header {
    seq: u16,
    session: u8,
    opcode: u8,
    size: u8,
    offset: u32,
}

fn header(p: &[u8; 251]) -> Header {
    Header {
        seq: u16::from_le_bytes([p[0], p[1]]),
        session: p[2],
        opcode: p[3],
        size: p[4],
        offset: u32::from_le_bytes([p[8], p[9], p[10], p[11]]),
    }
}

pub struct FtpService {
    tree: Box<dyn FileTree>,
    sessions: [Option<Session>; SESSIONS],
    burst: Option<Burst>,
}

impl std::fmt::Debug for FtpService {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FtpService")
            .field("sessions", &self.sessions)
            .field("burst", &self.burst)
            .finish()
    }
}

impl Default for FtpService {
    fn default() -> Self {
        Self::new(Box::new(NoFiles))
    }
}

/// CRC-32 of `bytes` as MAVLink FTP's CalcFileCRC32 computes it (see [`crc32_update`]).
pub fn crc32(bytes: &[u8]) -> u32 {
    crc32_update(0, bytes)
}

/// CRC-32 as MAVLink FTP's CalcFileCRC32 (PX4's crc32part: the IEEE polynomial, reflected,
/// initial value 0, no final xor).
fn crc32_update(mut crc: u32, bytes: &[u8]) -> u32 {
    for &b in bytes {
        crc ^= u32::from(b);
        for _ in 0..8 {
            crc = if crc & 1 != 0 {
                (crc >> 1) ^ 0xEDB8_8320
            } else {
                crc >> 1
            };
        }
    }
    crc
}

impl FtpService {
    pub fn new(tree: Box<dyn FileTree>) -> Self {
        Self {
            tree,
            sessions: Default::default(),
            burst: None,
        }
    }

    /// A FILE_TRANSFER_PROTOCOL from `from` on `link`; the replies go to `out`.
    pub fn handle(
        &mut self,
        link: LinkId,
        from: (u8, u8),
        m: &FILE_TRANSFER_PROTOCOL_DATA,
        out: &mut Vec<(Dest, MavMessage)>,
    ) {
        let h = header(&m.payload);
        let n = usize::from(h.size).min(DATA_LEN);
        let data = &m.payload[HEADER_LEN..HEADER_LEN + n];
        let path =
            String::from_utf8_lossy(data.split(|b| *b == 0).next().unwrap_or(&[])).into_owned();
        let reply = |opcode: u8, session: u8, offset: u32, data: &[u8], burst_complete: bool| {
            let mut p = [0u8; 251];
            p[0..2].copy_from_slice(&h.seq.wrapping_add(1).to_le_bytes());
            p[2] = session;
            p[3] = opcode;
            p[4] = data.len() as u8;
            p[5] = h.opcode;
            p[6] = u8::from(burst_complete);
            p[8..12].copy_from_slice(&offset.to_le_bytes());
            p[HEADER_LEN..HEADER_LEN + data.len()].copy_from_slice(data);
            (
                Dest::Link(link),
                MavMessage::FILE_TRANSFER_PROTOCOL(FILE_TRANSFER_PROTOCOL_DATA {
                    target_network: 0,
                    target_system: from.0,
                    target_component: from.1,
                    payload: p,
                }),
            )
        };
        let nak = |e: u8| reply(op::NAK, h.session, 0, &[e], false);
        let ack = |data: &[u8]| reply(op::ACK, h.session, h.offset, data, false);
        let msg = match h.opcode {
            op::NONE => return,
            op::TERMINATE_SESSION => match self.sessions.get_mut(usize::from(h.session)) {
                Some(s) if s.is_some() => {
                    *s = None;
                    if self.burst.is_some_and(|b| b.session == h.session) {
                        self.burst = None;
                    }
                    ack(&[])
                }
                _ => nak(err::INVALID_SESSION),
            },
            op::RESET_SESSIONS => {
                self.sessions = Default::default();
                self.burst = None;
                ack(&[])
            }
            op::LIST_DIRECTORY => match self.tree.list(&path) {
                None => nak(err::FILE_NOT_FOUND),
                Some(entries) => {
                    let mut buf = Vec::new();
                    for e in entries.iter().skip(h.offset as usize) {
                        let s = match e {
                            Entry::File { name, size } => format!("F{name}\t{size}\0"),
                            Entry::Dir { name } => format!("D{name}\0"),
                        };
                        if buf.len() + s.len() > DATA_LEN {
                            break;
                        }
                        buf.extend_from_slice(s.as_bytes());
                    }
                    if buf.is_empty() {
                        nak(err::EOF)
                    } else {
                        ack(&buf)
                    }
                }
            },
            op::OPEN_FILE_RO => match self.tree.size(&path) {
                None => nak(err::FILE_NOT_FOUND),
                Some(size) => match self.sessions.iter().position(Option::is_none) {
                    None => nak(err::NO_SESSIONS_AVAILABLE),
                    Some(i) => {
                        self.sessions[i] = Some(Session { path, size });
                        reply(op::ACK, i as u8, 0, &size.to_le_bytes(), false)
                    }
                },
            },
            op::READ_FILE => match self.session(h.session) {
                None => nak(err::INVALID_SESSION),
                Some(s) if h.offset >= s.size => nak(err::EOF),
                Some(s) => {
                    let want = if n == 0 { DATA_LEN } else { n };
                    let mut buf = [0u8; DATA_LEN];
                    match self.tree.read(&s.path, h.offset, &mut buf[..want]) {
                        Ok(0) => nak(err::EOF),
                        Ok(k) => ack(&buf[..k]),
                        Err(_) => nak(err::FAIL),
                    }
                }
            },
            op::BURST_READ_FILE => match self.session(h.session) {
                None => nak(err::INVALID_SESSION),
                Some(s) if h.offset >= s.size => nak(err::EOF),
                Some(_) => {
                    self.burst = Some(Burst {
                        link,
                        to: from,
                        session: h.session,
                        seq: h.seq,
                        offset: h.offset,
                        chunk: if n == 0 { DATA_LEN } else { n },
                    });
                    return;
                }
            },
            op::CALC_FILE_CRC32 => match self.tree.size(&path) {
                None => nak(err::FILE_NOT_FOUND),
                Some(size) => {
                    let mut crc = 0u32;
                    let mut at = 0u32;
                    let mut buf = [0u8; 4096];
                    let mut failed = false;
                    while at < size {
                        match self.tree.read(&path, at, &mut buf) {
                            Ok(0) => break,
                            Ok(k) => {
                                crc = crc32_update(crc, &buf[..k]);
                                at += k as u32;
                            }
                            Err(_) => {
                                failed = true;
                                break;
                            }
                        }
                    }
                    if failed {
                        nak(err::FAIL)
                    } else {
                        ack(&crc.to_le_bytes())
                    }
                }
            },
            o if op::WRITING.contains(&o) => nak(err::FILE_PROTECTED),
            _ => nak(err::UNKNOWN_COMMAND),
        };
        out.push(msg);
    }

    fn session(&self, id: u8) -> Option<Session> {
        self.sessions.get(usize::from(id))?.clone()
    }

    /// The next packets of a burst read: ACKs with data, the last with burst_complete (or a
    /// NAK EOF past the end).
    pub fn tick(&mut self, out: &mut Vec<(Dest, MavMessage)>) {
        for _ in 0..BURST {
            let Some(mut b) = self.burst else {
                return;
            };
            let Some(s) = self.session(b.session) else {
                self.burst = None;
                return;
            };
            let mut p = [0u8; 251];
            b.seq = b.seq.wrapping_add(1);
            p[0..2].copy_from_slice(&b.seq.to_le_bytes());
            p[2] = b.session;
            p[5] = op::BURST_READ_FILE;
            p[8..12].copy_from_slice(&b.offset.to_le_bytes());
            let mut buf = [0u8; DATA_LEN];
            let got = if b.offset >= s.size {
                Ok(0)
            } else {
                self.tree.read(&s.path, b.offset, &mut buf[..b.chunk])
            };
            match got {
                Ok(k) if k > 0 => {
                    let last = b.offset + k as u32 >= s.size;
                    p[3] = op::ACK;
                    p[4] = k as u8;
                    p[6] = u8::from(last);
                    p[HEADER_LEN..HEADER_LEN + k].copy_from_slice(&buf[..k]);
                    b.offset += k as u32;
                    self.burst = (!last).then_some(b);
                }
                other => {
                    p[3] = op::NAK;
                    p[4] = 1;
                    p[6] = 1;
                    p[HEADER_LEN] = if other.is_ok() { err::EOF } else { err::FAIL };
                    self.burst = None;
                }
            }
            out.push((
                Dest::Link(b.link),
                MavMessage::FILE_TRANSFER_PROTOCOL(FILE_TRANSFER_PROTOCOL_DATA {
                    target_network: 0,
                    target_system: b.to.0,
                    target_component: b.to.1,
                    payload: p,
                }),
            ));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Mem;

    const FILE: &str = "/logs/a.mcap";

    fn content() -> Vec<u8> {
        (0..1000u32).map(|i| (i * 13 % 256) as u8).collect()
    }

    impl FileTree for Mem {
        fn list(&mut self, path: &str) -> Option<Vec<Entry>> {
            match path.trim_end_matches('/') {
                "" => Some(vec![Entry::Dir {
                    name: "logs".into(),
                }]),
                "/logs" => Some(
                    (0..30)
                        .map(|i| Entry::File {
                            name: if i == 0 {
                                "a.mcap".into()
                            } else {
                                format!("flight-{i:02}.mcap")
                            },
                            size: if i == 0 { 1000 } else { i },
                        })
                        .collect(),
                ),
                _ => None,
            }
        }
        fn size(&mut self, path: &str) -> Option<u32> {
            (path == FILE).then_some(1000)
        }
        fn read(&mut self, path: &str, offset: u32, buf: &mut [u8]) -> std::io::Result<usize> {
            assert_eq!(path, FILE);
            let c = content();
            let o = (offset as usize).min(c.len());
            let k = buf.len().min(c.len() - o);
            buf[..k].copy_from_slice(&c[o..o + k]);
            Ok(k)
        }
    }

    fn request(
        seq: u16,
        session: u8,
        opcode: u8,
        offset: u32,
        data: &[u8],
    ) -> FILE_TRANSFER_PROTOCOL_DATA {
        let mut p = [0u8; 251];
        p[0..2].copy_from_slice(&seq.to_le_bytes());
        p[2] = session;
        p[3] = opcode;
        p[4] = data.len() as u8;
        p[8..12].copy_from_slice(&offset.to_le_bytes());
        p[HEADER_LEN..HEADER_LEN + data.len()].copy_from_slice(data);
        FILE_TRANSFER_PROTOCOL_DATA {
            target_network: 0,
            target_system: 1,
            target_component: 1,
            payload: p,
        }
    }

    fn ask(s: &mut FtpService, r: FILE_TRANSFER_PROTOCOL_DATA) -> Vec<[u8; 251]> {
        let mut out = Vec::new();
        s.handle(0, (245, 190), &r, &mut out);
        out.into_iter()
            .map(|(_, m)| match m {
                MavMessage::FILE_TRANSFER_PROTOCOL(f) => f.payload,
                other => panic!("{other:?}"),
            })
            .collect()
    }

    fn data(p: &[u8; 251]) -> &[u8] {
        &p[HEADER_LEN..HEADER_LEN + usize::from(p[4])]
    }

    #[test]
    fn a_listing_comes_in_pages_from_the_offset_asked_for_then_eof() {
        let mut s = FtpService::new(Box::new(Mem));
        let mut names = Vec::new();
        let mut seq = 0;
        loop {
            let r = ask(
                &mut s,
                request(seq, 0, op::LIST_DIRECTORY, names.len() as u32, b"/logs"),
            );
            assert_eq!(u16::from_le_bytes([r[0][0], r[0][1]]), seq + 1, "seq + 1");
            assert_eq!(r[0][5], op::LIST_DIRECTORY, "req_opcode");
            if r[0][3] == op::NAK {
                assert_eq!(data(&r[0]), [err::EOF]);
                break;
            }
            for e in data(&r[0]).split(|b| *b == 0).filter(|e| !e.is_empty()) {
                names.push(String::from_utf8(e.to_vec()).unwrap());
            }
            seq += 1;
        }
        assert_eq!(names.len(), 30);
        assert_eq!(names[0], "Fa.mcap\t1000");
        assert!(seq >= 2, "more than one page");
        let r = ask(&mut s, request(9, 0, op::LIST_DIRECTORY, 0, b"/nope"));
        assert_eq!(
            (r[0][3], data(&r[0])),
            (op::NAK, &[err::FILE_NOT_FOUND][..])
        );
    }

    #[test]
    fn a_file_reads_back_whole_by_read_and_by_burst_and_writes_are_refused() {
        let mut s = FtpService::new(Box::new(Mem));
        let r = ask(&mut s, request(1, 0, op::OPEN_FILE_RO, 0, FILE.as_bytes()));
        assert_eq!(r[0][3], op::ACK);
        let session = r[0][2];
        assert_eq!(data(&r[0]), 1000u32.to_le_bytes());
        let mut got = Vec::new();
        loop {
            let r = ask(
                &mut s,
                request(2, session, op::READ_FILE, got.len() as u32, &[0; 239]),
            );
            if r[0][3] == op::NAK {
                assert_eq!(data(&r[0]), [err::EOF]);
                break;
            }
            got.extend_from_slice(data(&r[0]));
        }
        assert_eq!(got, content());
        // Burst: one request, then packets on the ticks until burst_complete.
        assert!(ask(
            &mut s,
            request(3, session, op::BURST_READ_FILE, 100, &[0; 239])
        )
        .is_empty());
        let mut out = Vec::new();
        s.tick(&mut out);
        let mut burst = Vec::new();
        for (_, m) in &out {
            let MavMessage::FILE_TRANSFER_PROTOCOL(f) = m else {
                panic!()
            };
            assert_eq!(f.payload[3], op::ACK);
            burst.extend_from_slice(data(&f.payload));
        }
        let MavMessage::FILE_TRANSFER_PROTOCOL(last) = &out.last().unwrap().1 else {
            panic!()
        };
        assert_eq!(last.payload[6], 1, "burst_complete on the last");
        assert_eq!(burst, &content()[100..]);
        // CRC-32 of the file, then the session closes; writing is refused.
        let r = ask(
            &mut s,
            request(4, 0, op::CALC_FILE_CRC32, 0, FILE.as_bytes()),
        );
        assert_eq!(data(&r[0]), crc32_update(0, &content()).to_le_bytes());
        let r = ask(&mut s, request(5, session, op::TERMINATE_SESSION, 0, &[]));
        assert_eq!(r[0][3], op::ACK);
        let r = ask(&mut s, request(6, session, op::READ_FILE, 0, &[0; 10]));
        assert_eq!(data(&r[0]), [err::INVALID_SESSION]);
        let r = ask(&mut s, request(7, 0, 8, 0, FILE.as_bytes()));
        assert_eq!(
            (r[0][3], data(&r[0])),
            (op::NAK, &[err::FILE_PROTECTED][..])
        );
        let r = ask(&mut s, request(8, 0, 99, 0, &[]));
        assert_eq!(data(&r[0]), [err::UNKNOWN_COMMAND]);
    }

    #[test]
    fn crc32_matches_the_ieee_check_value_without_the_final_xor() {
        // The IEEE CRC-32 of "123456789" is 0xCBF43926 with init !0 and a final xor; PX4's
        // crc32part starts at 0 and has none.
        let with_init = !crc32_update(0xFFFF_FFFF, b"123456789");
        assert_eq!(with_init, 0xCBF4_3926);
    }
}
