//! Log download over MAVLink, as PX4 serves its ULogs and QGroundControl's Log Download page and
//! MAVSDK's LogFiles plugin fetch them: LOG_REQUEST_LIST -> one LOG_ENTRY per log (ids from 0,
//! oldest first; one entry with `num_logs` 0 when there is none), LOG_REQUEST_DATA -> LOG_DATA
//! packets of 90 bytes from the offset asked for (a short or empty one at the end of the file),
//! LOG_REQUEST_END stops a transfer, LOG_ERASE deletes the logs (refused while armed). Here the
//! logs are the flight logs (MCAP) of the log directory, the one being written excluded.
//!
//! [`LogService`] is pure: the files are behind [`LogStore`], which the node implements on the
//! log directory. A transfer is sent [`BURST`] packets per tick (every 5 ms of wall time: about
//! 1.1 MB/s, what a loopback UDP socket's default buffer takes without loss); a new request
//! replaces the one under way, as MAVSDK's re-requests of missing parts expect.

use link::common::*;
use link::MavMessage;

use super::{Dest, LinkId};

/// One log as a ground station sees it.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LogFileInfo {
    pub size: u32,
    /// UTC seconds of its start (0: unknown).
    pub time_utc: u32,
}

/// The logs a ground station may download (the node's log directory).
pub trait LogStore: Send {
    /// The logs, oldest first.
    fn list(&mut self) -> Vec<LogFileInfo>;
    /// Reads from log `index` of the last [`Self::list`] at `ofs` into `buf`; the bytes read.
    fn read(&mut self, index: usize, ofs: u64, buf: &mut [u8]) -> std::io::Result<usize>;
    /// Deletes every log of the last listing; how many were deleted.
    fn erase(&mut self) -> std::io::Result<usize>;
}

/// No logs (logging off, or a test).
#[derive(Debug, Default)]
pub struct NoLogs;

impl LogStore for NoLogs {
    fn list(&mut self) -> Vec<LogFileInfo> {
        Vec::new()
    }
    fn read(&mut self, _: usize, _: u64, _: &mut [u8]) -> std::io::Result<usize> {
        Ok(0)
    }
    fn erase(&mut self) -> std::io::Result<usize> {
        Ok(0)
    }
}

/// LOG_DATA packets per tick.
pub const BURST: usize = 64;
const DATA_LEN: usize = 90;

#[derive(Debug, Clone, Copy)]
struct Transfer {
    link: LinkId,
    id: u16,
    next: u32,
    end: u32,
}

pub struct LogService {
    store: Box<dyn LogStore>,
    entries: Option<Vec<LogFileInfo>>,
    transfer: Option<Transfer>,
    /// LOG_DATA packets sent (for the stats).
    pub packets: u64,
}

impl std::fmt::Debug for LogService {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LogService")
            .field("entries", &self.entries)
            .field("transfer", &self.transfer)
            .finish()
    }
}

impl Default for LogService {
    fn default() -> Self {
        Self::new(Box::new(NoLogs))
    }
}

/// What a log message asks the server to do besides sending.
#[derive(Debug, Clone, PartialEq)]
pub enum LogNote {
    Text(crate::vehicle::Severity, String),
}

impl LogService {
    pub fn new(store: Box<dyn LogStore>) -> Self {
        Self {
            store,
            entries: None,
            transfer: None,
            packets: 0,
        }
    }

    fn entries(&mut self) -> &[LogFileInfo] {
        if self.entries.is_none() {
            self.entries = Some(self.store.list());
        }
        self.entries.as_deref().unwrap_or_default()
    }

    /// A log message from `link`; `None` when `msg` is not one. `armed` refuses LOG_ERASE.
    pub fn handle(
        &mut self,
        link: LinkId,
        msg: &MavMessage,
        armed: bool,
        out: &mut Vec<(Dest, MavMessage)>,
    ) -> Option<Vec<LogNote>> {
        let mut notes = Vec::new();
        match msg {
            MavMessage::LOG_REQUEST_LIST(r) => {
                self.entries = Some(self.store.list());
                let entries = self.entries();
                let n = entries.len().min(usize::from(u16::MAX)) as u16;
                let last = n.saturating_sub(1);
                if n == 0 {
                    out.push((Dest::Link(link), entry(0, 0, 0, LogFileInfo::default())));
                }
                let end = r.end.min(last);
                for id in r.start..=end {
                    if id >= n {
                        break;
                    }
                    let e = entries[usize::from(id)];
                    out.push((Dest::Link(link), entry(id, n, last, e)));
                }
            }
            MavMessage::LOG_REQUEST_DATA(r) => {
                let Some(e) = self.entries().get(usize::from(r.id)).copied() else {
                    notes.push(LogNote::Text(
                        crate::vehicle::Severity::Warning,
                        format!("Log {} does not exist (ask LOG_REQUEST_LIST first)", r.id),
                    ));
                    return Some(notes);
                };
                let ofs = r.ofs.min(e.size);
                let end = ofs.saturating_add(r.count).min(e.size);
                self.transfer = Some(Transfer {
                    link,
                    id: r.id,
                    next: ofs,
                    end,
                });
                if ofs == end {
                    // Nothing to send: an empty packet says where the file ends.
                    self.send_packet(link, r.id, ofs, &[], out);
                    self.transfer = None;
                }
            }
            MavMessage::LOG_REQUEST_END(_) => self.transfer = None,
            MavMessage::LOG_ERASE(_) => {
                if armed {
                    notes.push(LogNote::Text(
                        crate::vehicle::Severity::Warning,
                        "Log erase refused: armed".into(),
                    ));
                } else {
                    self.transfer = None;
                    // What is erased is what the ground station was shown.
                    let _ = self.entries();
                    let text = match self.store.erase() {
                        Ok(n) => format!("Logs erased: {n}"),
                        Err(e) => format!("Log erase failed: {e}"),
                    };
                    notes.push(LogNote::Text(crate::vehicle::Severity::Info, text));
                    self.entries = None;
                }
            }
            _ => return None,
        }
        Some(notes)
    }

    /// The next packets of the transfer under way.
    pub fn tick(&mut self, out: &mut Vec<(Dest, MavMessage)>) {
        for _ in 0..BURST {
            let Some(t) = self.transfer else {
                return;
            };
            let want = ((t.end - t.next) as usize).min(DATA_LEN);
            let mut buf = [0u8; DATA_LEN];
            // A read error ends the transfer with an empty packet, as the end of the file does
            // (the client sees it short of the size LOG_ENTRY gave).
            let got = self
                .store
                .read(usize::from(t.id), u64::from(t.next), &mut buf[..want])
                .unwrap_or_default();
            self.send_packet(t.link, t.id, t.next, &buf[..got], out);
            let next = t.next + got as u32;
            self.transfer =
                (got == want && got > 0 && next < t.end).then_some(Transfer { next, ..t });
        }
    }

    fn send_packet(
        &mut self,
        link: LinkId,
        id: u16,
        ofs: u32,
        bytes: &[u8],
        out: &mut Vec<(Dest, MavMessage)>,
    ) {
        let mut data = [0u8; DATA_LEN];
        data[..bytes.len()].copy_from_slice(bytes);
        self.packets += 1;
        out.push((
            Dest::Link(link),
            MavMessage::LOG_DATA(LOG_DATA_DATA {
                ofs,
                id,
                count: bytes.len() as u8,
                data,
            }),
        ));
    }
}

fn entry(id: u16, num_logs: u16, last_log_num: u16, e: LogFileInfo) -> MavMessage {
    MavMessage::LOG_ENTRY(LOG_ENTRY_DATA {
        time_utc: e.time_utc,
        size: e.size,
        id,
        num_logs,
        last_log_num,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Logs in memory.
    struct Mem(Vec<Vec<u8>>);

    impl LogStore for Mem {
        fn list(&mut self) -> Vec<LogFileInfo> {
            self.0
                .iter()
                .map(|b| LogFileInfo {
                    size: b.len() as u32,
                    time_utc: 1_766_000_000,
                })
                .collect()
        }
        fn read(&mut self, i: usize, ofs: u64, buf: &mut [u8]) -> std::io::Result<usize> {
            let b = &self.0[i];
            let ofs = (ofs as usize).min(b.len());
            let n = buf.len().min(b.len() - ofs);
            buf[..n].copy_from_slice(&b[ofs..ofs + n]);
            Ok(n)
        }
        fn erase(&mut self) -> std::io::Result<usize> {
            let n = self.0.len();
            self.0.clear();
            Ok(n)
        }
    }

    fn service(logs: Vec<Vec<u8>>) -> LogService {
        LogService::new(Box::new(Mem(logs)))
    }

    fn list(s: &mut LogService) -> Vec<LOG_ENTRY_DATA> {
        let mut out = Vec::new();
        let m = MavMessage::LOG_REQUEST_LIST(LOG_REQUEST_LIST_DATA {
            start: 0,
            end: 0xffff,
            target_system: 1,
            target_component: 1,
        });
        s.handle(0, &m, false, &mut out).unwrap();
        out.into_iter()
            .map(|(_, m)| match m {
                MavMessage::LOG_ENTRY(e) => e,
                other => panic!("{other:?}"),
            })
            .collect()
    }

    /// Requests `count` bytes of log `id` from `ofs` and ticks until the transfer ends.
    fn download(s: &mut LogService, id: u16, ofs: u32, count: u32) -> Vec<LOG_DATA_DATA> {
        let mut out = Vec::new();
        let m = MavMessage::LOG_REQUEST_DATA(LOG_REQUEST_DATA_DATA {
            ofs,
            count,
            id,
            target_system: 1,
            target_component: 1,
        });
        s.handle(3, &m, false, &mut out).unwrap();
        for _ in 0..1000 {
            s.tick(&mut out);
        }
        out.into_iter()
            .map(|(d, m)| {
                assert_eq!(d, Dest::Link(3), "to the link that asked");
                match m {
                    MavMessage::LOG_DATA(d) => d,
                    other => panic!("{other:?}"),
                }
            })
            .collect()
    }

    #[test]
    fn the_list_has_one_entry_per_log_and_an_empty_store_says_none() {
        let mut s = service(vec![vec![1; 10], vec![2; 2000]]);
        let e = list(&mut s);
        assert_eq!(e.len(), 2);
        assert_eq!(
            (e[1].id, e[1].size, e[1].num_logs, e[1].last_log_num),
            (1, 2000, 2, 1)
        );
        let e = list(&mut service(vec![]));
        assert_eq!(e.len(), 1);
        assert_eq!(e[0].num_logs, 0);
    }

    #[test]
    fn a_download_is_the_file_byte_for_byte_in_90_byte_packets_from_any_offset() {
        let file: Vec<u8> = (0..10_000u32).map(|i| (i * 7 % 251) as u8).collect();
        let mut s = service(vec![vec![0; 3], file.clone()]);
        list(&mut s);
        let packets = download(&mut s, 1, 0, u32::MAX);
        let mut got = Vec::new();
        for p in &packets {
            assert_eq!(p.ofs as usize, got.len());
            got.extend_from_slice(&p.data[..p.count as usize]);
        }
        assert_eq!(got, file);
        assert_eq!(packets.len(), 10_000usize.div_ceil(90));
        // A part of it (as MAVSDK re-requests a missing bin).
        let part = download(&mut s, 1, 900, 180);
        assert_eq!(part.len(), 2);
        assert_eq!(&part[1].data[..90], &file[990..1080]);
        // Past the end: one empty packet at the end.
        let end = download(&mut s, 1, 20_000, 90);
        assert_eq!((end.len(), end[0].ofs, end[0].count), (1, 10_000, 0));
    }

    #[test]
    fn end_stops_a_transfer_and_erase_is_refused_while_armed() {
        let mut s = service(vec![vec![5; 100_000]]);
        list(&mut s);
        let mut out = Vec::new();
        let req = MavMessage::LOG_REQUEST_DATA(LOG_REQUEST_DATA_DATA {
            ofs: 0,
            count: u32::MAX,
            id: 0,
            target_system: 1,
            target_component: 1,
        });
        s.handle(0, &req, false, &mut out);
        s.tick(&mut out);
        assert_eq!(out.len(), BURST);
        let end = MavMessage::LOG_REQUEST_END(LOG_REQUEST_END_DATA::default());
        s.handle(0, &end, false, &mut out);
        s.tick(&mut out);
        assert_eq!(out.len(), BURST, "nothing after LOG_REQUEST_END");
        let erase = MavMessage::LOG_ERASE(LOG_ERASE_DATA::default());
        let notes = s.handle(0, &erase, true, &mut out).unwrap();
        assert!(matches!(&notes[..], [LogNote::Text(_, t)] if t.contains("armed")));
        assert_eq!(list(&mut s).len(), 1);
        let notes = s.handle(0, &erase, false, &mut out).unwrap();
        assert!(matches!(&notes[..], [LogNote::Text(_, t)] if t == "Logs erased: 1"));
        assert_eq!(list(&mut s)[0].num_logs, 0);
    }
}
