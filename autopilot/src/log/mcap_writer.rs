//! [`McapWriter`]: the MCAP container (spec v0, <https://mcap.dev/spec>) written by hand, so
//! that the chunk compression can be paced.
//!
//! Why not `mcap::Writer`: it streams every record field by field into zstd (a dozen small
//! writes per message, each one a `ZSTD_compressStream` call and a CRC update), and zstd only
//! compresses once it holds a whole 128 kB block, in one go: about 0.6 ms, which on the lockstep
//! path is one frame stalled 25 times over. Here records are appended to a plain buffer (the
//! chunk, uncompressed) and [`McapWriter::compress_some`] compresses what has accumulated in
//! slices of [`McapWriter::new`]'s `slice_bytes`, each ending in a zstd block flush, so the work
//! arrives a few kilobytes at a time, in the flight loop's wait for the simulator. Each chunk is
//! one zstd frame; the window spans the whole chunk, so later slices still find their matches
//! in earlier ones (small slices cost some ratio: zstd's per-block entropy tables).
//!
//! What it writes: header; schema and channel records at the start of the chunk that first
//! uses them (so a linear reader of a cut-off file has them); zstd chunks, each followed by its
//! message index records; metadata and attachment records between chunks; data end; summary
//! (schemas, channels, statistics, metadata, attachment and chunk indexes, summary offsets);
//! footer. Each chunk carries the CRC-32 of its uncompressed records (computed slice by slice as
//! they are compressed), so a reader that validates it (the review, the Python `mcap` reader)
//! refuses a damaged chunk instead of decoding garbage; the data and summary section CRCs are 0
//! ("not computed", as the spec allows).

use std::collections::BTreeMap;
use std::io::{self, Write};

use zstd::stream::raw::{Encoder, InBuffer, Operation, OutBuffer};

/// The MCAP magic, at both ends of the file.
pub const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

mod op {
    pub const HEADER: u8 = 0x01;
    pub const FOOTER: u8 = 0x02;
    pub const SCHEMA: u8 = 0x03;
    pub const CHANNEL: u8 = 0x04;
    pub const MESSAGE: u8 = 0x05;
    pub const CHUNK: u8 = 0x06;
    pub const MESSAGE_INDEX: u8 = 0x07;
    pub const CHUNK_INDEX: u8 = 0x08;
    pub const ATTACHMENT: u8 = 0x09;
    pub const ATTACHMENT_INDEX: u8 = 0x0A;
    pub const STATISTICS: u8 = 0x0B;
    pub const METADATA: u8 = 0x0C;
    pub const METADATA_INDEX: u8 = 0x0D;
    pub const SUMMARY_OFFSET: u8 = 0x0E;
    pub const DATA_END: u8 = 0x0F;
}

/// Little-endian field writers over a byte buffer.
trait Put {
    fn u8(&mut self, v: u8);
    fn u16(&mut self, v: u16);
    fn u32(&mut self, v: u32);
    fn u64(&mut self, v: u64);
    fn str(&mut self, s: &str);
    /// Opcode and a placeholder length; returns where the length goes, for [`Put::close`].
    fn open(&mut self, opcode: u8) -> usize;
    /// Patches the record length written by [`Put::open`].
    fn close(&mut self, at: usize);
    fn string_map(&mut self, m: &BTreeMap<String, String>);
}

impl Put for Vec<u8> {
    fn u8(&mut self, v: u8) {
        self.push(v);
    }
    fn u16(&mut self, v: u16) {
        self.extend_from_slice(&v.to_le_bytes());
    }
    fn u32(&mut self, v: u32) {
        self.extend_from_slice(&v.to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.extend_from_slice(&v.to_le_bytes());
    }
    fn str(&mut self, s: &str) {
        self.u32(s.len() as u32);
        self.extend_from_slice(s.as_bytes());
    }
    fn open(&mut self, opcode: u8) -> usize {
        self.push(opcode);
        let at = self.len();
        self.u64(0);
        at
    }
    fn close(&mut self, at: usize) {
        let len = (self.len() - at - 8) as u64;
        self[at..at + 8].copy_from_slice(&len.to_le_bytes());
    }
    fn string_map(&mut self, m: &BTreeMap<String, String>) {
        let at = self.len();
        self.u32(0);
        for (k, v) in m {
            self.str(k);
            self.str(v);
        }
        let len = (self.len() - at - 4) as u32;
        self[at..at + 4].copy_from_slice(&len.to_le_bytes());
    }
}

#[derive(Debug, Clone)]
struct Schema {
    name: String,
    encoding: String,
    data: Vec<u8>,
}

#[derive(Debug, Clone)]
struct Channel {
    schema_id: u16,
    topic: String,
    encoding: String,
    /// Index entries (log time, offset in the chunk's records) of the open chunk.
    index: Vec<(u64, u64)>,
    messages: u64,
}

#[derive(Debug, Clone)]
struct ChunkIndex {
    start_ns: u64,
    end_ns: u64,
    offset: u64,
    length: u64,
    message_index_offsets: Vec<(u16, u64)>,
    message_index_length: u64,
    compressed_size: u64,
    uncompressed_size: u64,
}

#[derive(Debug, Clone)]
struct NamedIndex {
    offset: u64,
    length: u64,
    name: String,
    /// Attachments: log time, create time, data size, media type.
    attachment: Option<(u64, u64, u64, String)>,
}

/// Writes one MCAP file; see the module docs.
pub struct McapWriter<W: Write> {
    /// `None` once finished.
    out: Option<W>,
    /// Bytes written to `out` so far (file offsets).
    pos: u64,
    schemas: Vec<Schema>,
    channels: Vec<Channel>,
    /// Channels (and schemas) whose record is not yet in the data section.
    unannounced: Vec<u16>,
    schemas_announced: usize,
    /// The open chunk's records, uncompressed.
    records: Vec<u8>,
    /// `records[..fed]` has gone through the compressor into `compressed`.
    fed: usize,
    /// `records.len()` at the previous [`Self::compress_some`].
    len_at_frame_end: usize,
    compressed: Vec<u8>,
    encoder: Encoder<'static>,
    /// CRC-32 of `records[..fed]`.
    crc: crc32fast::Hasher,
    chunk_bounds: Option<(u64, u64)>,
    chunk_bytes: usize,
    slice_bytes: usize,
    chunk_indexes: Vec<ChunkIndex>,
    metadata_indexes: Vec<NamedIndex>,
    attachment_indexes: Vec<NamedIndex>,
    message_bounds: Option<(u64, u64)>,
    messages: u64,
    /// Scratch for records outside chunks.
    scratch: Vec<u8>,
}

impl<W: Write> std::fmt::Debug for McapWriter<W> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("McapWriter")
            .field("pos", &self.pos)
            .field("channels", &self.channels.len())
            .field("messages", &self.messages)
            .finish_non_exhaustive()
    }
}

impl<W: Write> McapWriter<W> {
    /// Writes the magic and the header. Chunks close once their records exceed `chunk_bytes`
    /// (uncompressed); [`Self::compress_some`] compresses `slice_bytes` at a time (0: only at
    /// the end of the chunk).
    pub fn new(
        out: W,
        profile: &str,
        library: &str,
        zstd_level: i32,
        chunk_bytes: usize,
        slice_bytes: usize,
    ) -> io::Result<Self> {
        let mut w = Self {
            out: Some(out),
            pos: 0,
            schemas: Vec::new(),
            channels: Vec::new(),
            unannounced: Vec::new(),
            schemas_announced: 0,
            records: Vec::with_capacity(chunk_bytes + 64 * 1024),
            fed: 0,
            len_at_frame_end: 0,
            compressed: Vec::with_capacity(chunk_bytes / 2),
            encoder: Encoder::new(zstd_level)?,
            crc: crc32fast::Hasher::new(),
            chunk_bounds: None,
            chunk_bytes: chunk_bytes.max(1),
            slice_bytes,
            chunk_indexes: Vec::new(),
            metadata_indexes: Vec::new(),
            attachment_indexes: Vec::new(),
            message_bounds: None,
            messages: 0,
            scratch: Vec::new(),
        };
        let mut b = Vec::new();
        b.extend_from_slice(MAGIC);
        let at = b.open(op::HEADER);
        b.str(profile);
        b.str(library);
        b.close(at);
        w.emit(&b)?;
        Ok(w)
    }

    fn emit(&mut self, bytes: &[u8]) -> io::Result<()> {
        let out = self.out.as_mut().ok_or_else(finished)?;
        out.write_all(bytes)?;
        self.pos += bytes.len() as u64;
        Ok(())
    }

    /// Registers a schema; ids start at 1.
    pub fn add_schema(&mut self, name: &str, encoding: &str, data: &[u8]) -> u16 {
        self.schemas.push(Schema {
            name: name.into(),
            encoding: encoding.into(),
            data: data.to_vec(),
        });
        self.schemas.len() as u16
    }

    /// Registers a channel; ids start at 0. Its record (and its schema's) goes into the chunk
    /// of its first message.
    pub fn add_channel(&mut self, schema_id: u16, topic: &str, encoding: &str) -> u16 {
        let id = self.channels.len() as u16;
        self.channels.push(Channel {
            schema_id,
            topic: topic.into(),
            encoding: encoding.into(),
            index: Vec::new(),
            messages: 0,
        });
        self.unannounced.push(id);
        id
    }

    fn schema_record(b: &mut Vec<u8>, id: u16, s: &Schema) {
        let at = b.open(op::SCHEMA);
        b.u16(id);
        b.str(&s.name);
        b.str(&s.encoding);
        b.u32(s.data.len() as u32);
        b.extend_from_slice(&s.data);
        b.close(at);
    }

    fn channel_record(b: &mut Vec<u8>, id: u16, c: &Channel) {
        let at = b.open(op::CHANNEL);
        b.u16(id);
        b.u16(c.schema_id);
        b.str(&c.topic);
        b.str(&c.encoding);
        b.string_map(&BTreeMap::new());
        b.close(at);
    }

    fn announce(&mut self) {
        while self.schemas_announced < self.schemas.len() {
            let id = self.schemas_announced;
            Self::schema_record(&mut self.records, id as u16 + 1, &self.schemas[id]);
            self.schemas_announced += 1;
        }
        for id in std::mem::take(&mut self.unannounced) {
            Self::channel_record(&mut self.records, id, &self.channels[id as usize]);
        }
    }

    /// Appends a message on `channel` at `time_ns` (log and publish time) whose data `encode`
    /// writes into the buffer it is given (the chunk itself: no copy). An error from `encode`
    /// leaves no trace of the message.
    pub fn write_message<E>(
        &mut self,
        channel: u16,
        time_ns: u64,
        encode: impl FnOnce(&mut Vec<u8>) -> Result<(), E>,
    ) -> Result<(), E> {
        if !self.unannounced.is_empty() {
            self.announce();
        }
        let start = self.records.len();
        let at = self.records.open(op::MESSAGE);
        self.records.u16(channel);
        self.records.u32(0);
        self.records.u64(time_ns);
        self.records.u64(time_ns);
        if let Err(e) = encode(&mut self.records) {
            self.records.truncate(start);
            return Err(e);
        }
        self.records.close(at);
        let ch = &mut self.channels[channel as usize];
        ch.index.push((time_ns, start as u64));
        ch.messages += 1;
        self.messages += 1;
        let widen = |b: Option<(u64, u64)>| {
            Some(b.map_or((time_ns, time_ns), |(s, e)| {
                (s.min(time_ns), e.max(time_ns))
            }))
        };
        self.chunk_bounds = widen(self.chunk_bounds);
        self.message_bounds = widen(self.message_bounds);
        Ok(())
    }

    /// The open chunk has reached its size: close it ([`Self::finish_chunk`]).
    pub fn chunk_full(&self) -> bool {
        self.records.len() >= self.chunk_bytes
    }

    /// Uncompressed bytes of the open chunk not compressed yet.
    pub fn pending_bytes(&self) -> usize {
        self.records.len() - self.fed
    }

    /// Called once per frame: compresses one slice when at least a slice is waiting, unless
    /// this frame already wrote more than half a slice of records (the frames where many
    /// topics are due) and the backlog is still short; closes the chunk when it is full.
    pub fn compress_some(&mut self) -> io::Result<()> {
        let written = self.records.len().saturating_sub(self.len_at_frame_end);
        let pending = self.pending_bytes();
        let busy_frame = 2 * written > self.slice_bytes && pending < 4 * self.slice_bytes;
        if self.records.len() >= self.chunk_bytes {
            self.finish_chunk()?;
        } else if self.slice_bytes > 0 && pending >= self.slice_bytes && !busy_frame {
            let end = self.fed + self.slice_bytes;
            self.feed(end, false)?;
        }
        self.len_at_frame_end = self.records.len();
        Ok(())
    }

    /// Compresses `records[fed..end]`, then flushes a block (or ends the frame).
    fn feed(&mut self, end: usize, last: bool) -> io::Result<()> {
        let n = end - self.fed;
        self.compressed
            .reserve(zstd::zstd_safe::compress_bound(n) + 64);
        let mut input = InBuffer::around(&self.records[self.fed..end]);
        while input.pos() < n {
            {
                let len = self.compressed.len();
                let mut output = OutBuffer::around_pos(&mut self.compressed, len);
                self.encoder.run(&mut input, &mut output)?;
            }
            if self.compressed.capacity() - self.compressed.len() < 1024 {
                self.compressed.reserve(64 * 1024);
            }
        }
        self.crc.update(&self.records[self.fed..end]);
        self.fed = end;
        loop {
            if self.compressed.capacity() - self.compressed.len() < 1024 {
                self.compressed.reserve(64 * 1024);
            }
            let mut output = {
                let len = self.compressed.len();
                OutBuffer::around_pos(&mut self.compressed, len)
            };
            let remaining = if last {
                self.encoder.finish(&mut output, true)?
            } else {
                self.encoder.flush(&mut output)?
            };
            if remaining == 0 {
                return Ok(());
            }
        }
    }

    /// Compresses the rest of the open chunk and writes it with its message indexes.
    pub fn finish_chunk(&mut self) -> io::Result<()> {
        if self.records.is_empty() {
            return Ok(());
        }
        self.feed(self.records.len(), true)?;
        let (start_ns, end_ns) = self.chunk_bounds.unwrap_or((0, 0));
        let offset = self.pos;
        let mut b = std::mem::take(&mut self.scratch);
        b.clear();
        let at = b.open(op::CHUNK);
        b.u64(start_ns);
        b.u64(end_ns);
        b.u64(self.records.len() as u64);
        b.u32(std::mem::take(&mut self.crc).finalize());
        b.str("zstd");
        b.u64(self.compressed.len() as u64);
        let header_len = b.len() as u64 + self.compressed.len() as u64 - at as u64 - 8;
        b[at..at + 8].copy_from_slice(&header_len.to_le_bytes());
        let length = b.len() as u64 + self.compressed.len() as u64;
        let head = std::mem::take(&mut b);
        let result = self.emit(&head).and_then(|()| {
            let data = std::mem::take(&mut self.compressed);
            let r = self.emit(&data);
            self.compressed = data;
            r
        });
        b = head;
        result?;
        b.clear();
        let index_start = self.pos;
        let mut message_index_offsets = Vec::new();
        for (id, ch) in self.channels.iter_mut().enumerate() {
            if ch.index.is_empty() {
                continue;
            }
            message_index_offsets.push((id as u16, index_start + b.len() as u64));
            let at = b.open(op::MESSAGE_INDEX);
            b.u16(id as u16);
            b.u32((ch.index.len() * 16) as u32);
            for &(t, o) in &ch.index {
                b.u64(t);
                b.u64(o);
            }
            b.close(at);
            ch.index.clear();
        }
        self.emit(&b)?;
        self.chunk_indexes.push(ChunkIndex {
            start_ns,
            end_ns,
            offset,
            length,
            message_index_offsets,
            message_index_length: b.len() as u64,
            compressed_size: self.compressed.len() as u64,
            uncompressed_size: self.records.len() as u64,
        });
        self.scratch = b;
        self.records.clear();
        self.compressed.clear();
        self.fed = 0;
        self.len_at_frame_end = 0;
        self.chunk_bounds = None;
        self.encoder.reinit()
    }

    /// Writes a metadata record (after closing the open chunk: metadata is not allowed inside).
    pub fn write_metadata(
        &mut self,
        name: &str,
        metadata: &BTreeMap<String, String>,
    ) -> io::Result<()> {
        let (offset, length) = self.write_record(op::METADATA, |b| {
            b.str(name);
            b.string_map(metadata);
        })?;
        self.metadata_indexes.push(NamedIndex {
            offset,
            length,
            name: name.into(),
            attachment: None,
        });
        Ok(())
    }

    /// Writes an attachment record (between chunks).
    pub fn attach(
        &mut self,
        log_time_ns: u64,
        create_time_ns: u64,
        name: &str,
        media_type: &str,
        data: &[u8],
    ) -> io::Result<()> {
        let (offset, length) = self.write_record(op::ATTACHMENT, |b| {
            b.u64(log_time_ns);
            b.u64(create_time_ns);
            b.str(name);
            b.str(media_type);
            b.u64(data.len() as u64);
            b.extend_from_slice(data);
            b.u32(0);
        })?;
        self.attachment_indexes.push(NamedIndex {
            offset,
            length,
            name: name.into(),
            attachment: Some((
                log_time_ns,
                create_time_ns,
                data.len() as u64,
                media_type.into(),
            )),
        });
        Ok(())
    }

    /// Writes one record between the chunks (closing the open chunk first): `opcode`, its
    /// content written by `content`. Returns where it starts in the file and its length.
    fn write_record(
        &mut self,
        opcode: u8,
        content: impl FnOnce(&mut Vec<u8>),
    ) -> io::Result<(u64, u64)> {
        self.finish_chunk()?;
        let mut b = Vec::new();
        let at = b.open(opcode);
        content(&mut b);
        b.close(at);
        let offset = self.pos;
        self.emit(&b)?;
        Ok((offset, b.len() as u64))
    }

    /// Closes the open chunk and flushes the output.
    pub fn flush(&mut self) -> io::Result<()> {
        self.finish_chunk()?;
        self.out.as_mut().ok_or_else(finished)?.flush()
    }

    /// Messages written so far.
    pub fn messages(&self) -> u64 {
        self.messages
    }

    /// Writes data end, summary and footer; returns the output. (Dropping an unfinished
    /// writer finishes the file too, ignoring errors.)
    pub fn finish(mut self) -> io::Result<W> {
        self.write_summary()?;
        self.out.take().ok_or_else(finished)
    }

    fn write_summary(&mut self) -> io::Result<()> {
        self.write_record(op::DATA_END, |b| b.u32(0))?;

        let summary_start = self.pos;
        let mut b = Vec::new();
        let mut groups: Vec<(u8, u64, u64)> = Vec::new();
        let mut group = |b: &mut Vec<u8>, opcode: u8, start: usize| {
            if b.len() > start {
                groups.push((
                    opcode,
                    summary_start + start as u64,
                    (b.len() - start) as u64,
                ));
            }
        };
        let s = b.len();
        for (i, sc) in self.schemas.iter().enumerate() {
            Self::schema_record(&mut b, i as u16 + 1, sc);
        }
        group(&mut b, op::SCHEMA, s);
        let s = b.len();
        for (i, ch) in self.channels.iter().enumerate() {
            Self::channel_record(&mut b, i as u16, ch);
        }
        group(&mut b, op::CHANNEL, s);
        let s = b.len();
        let (start_ns, end_ns) = self.message_bounds.unwrap_or((0, 0));
        let at = b.open(op::STATISTICS);
        b.u64(self.messages);
        b.u16(self.schemas.len() as u16);
        b.u32(self.channels.len() as u32);
        b.u32(self.attachment_indexes.len() as u32);
        b.u32(self.metadata_indexes.len() as u32);
        b.u32(self.chunk_indexes.len() as u32);
        b.u64(start_ns);
        b.u64(end_ns);
        let counts: Vec<(u16, u64)> = (self.channels.iter().enumerate())
            .filter(|(_, c)| c.messages > 0)
            .map(|(i, c)| (i as u16, c.messages))
            .collect();
        b.u32((counts.len() * 10) as u32);
        for (id, n) in counts {
            b.u16(id);
            b.u64(n);
        }
        b.close(at);
        group(&mut b, op::STATISTICS, s);
        let s = b.len();
        for m in &self.metadata_indexes {
            let at = b.open(op::METADATA_INDEX);
            b.u64(m.offset);
            b.u64(m.length);
            b.str(&m.name);
            b.close(at);
        }
        group(&mut b, op::METADATA_INDEX, s);
        let s = b.len();
        for a in &self.attachment_indexes {
            let (log_ns, create_ns, size, media) = a.attachment.clone().unwrap_or_default();
            let at = b.open(op::ATTACHMENT_INDEX);
            b.u64(a.offset);
            b.u64(a.length);
            b.u64(log_ns);
            b.u64(create_ns);
            b.u64(size);
            b.str(&a.name);
            b.str(&media);
            b.close(at);
        }
        group(&mut b, op::ATTACHMENT_INDEX, s);
        let s = b.len();
        for c in &self.chunk_indexes {
            let at = b.open(op::CHUNK_INDEX);
            b.u64(c.start_ns);
            b.u64(c.end_ns);
            b.u64(c.offset);
            b.u64(c.length);
            b.u32((c.message_index_offsets.len() * 10) as u32);
            for &(id, o) in &c.message_index_offsets {
                b.u16(id);
                b.u64(o);
            }
            b.u64(c.message_index_length);
            b.str("zstd");
            b.u64(c.compressed_size);
            b.u64(c.uncompressed_size);
            b.close(at);
        }
        group(&mut b, op::CHUNK_INDEX, s);
        let summary_offset_start = summary_start + b.len() as u64;
        for (opcode, start, length) in groups {
            let at = b.open(op::SUMMARY_OFFSET);
            b.u8(opcode);
            b.u64(start);
            b.u64(length);
            b.close(at);
        }
        let at = b.open(op::FOOTER);
        b.u64(summary_start);
        b.u64(summary_offset_start);
        b.u32(0);
        b.close(at);
        b.extend_from_slice(MAGIC);
        self.emit(&b)?;
        self.out.as_mut().ok_or_else(finished)?.flush()
    }
}

fn finished() -> io::Error {
    io::Error::other("the MCAP file is already finished")
}

impl<W: Write> Drop for McapWriter<W> {
    fn drop(&mut self) {
        if self.out.is_some() {
            let _ = self.write_summary();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn file(slice_bytes: usize, chunk_bytes: usize) -> Vec<u8> {
        let mut w = McapWriter::new(Vec::new(), "", "test", 1, chunk_bytes, slice_bytes).unwrap();
        let s = w.add_schema("t.A", "jsonschema", br#"{"type":"object"}"#);
        let a = w.add_channel(s, "/a", "json");
        let mut m = BTreeMap::new();
        m.insert("k".to_string(), "v".to_string());
        w.write_metadata("flight", &m).unwrap();
        for i in 0..2000u64 {
            if i == 700 {
                let b = w.add_channel(s, "/b", "json");
                w.write_message(b, i * 1000, |buf| {
                    buf.extend_from_slice(b"{\"b\":1}");
                    Ok::<_, ()>(())
                })
                .unwrap();
            }
            w.write_message(a, i * 1000, |buf| {
                buf.extend_from_slice(
                    format!(
                        "{{\"i\":{i},\"pad\":\"{}\"}}",
                        "x".repeat((i % 50) as usize)
                    )
                    .as_bytes(),
                );
                Ok::<_, ()>(())
            })
            .unwrap();
            w.compress_some().unwrap();
        }
        assert!(w
            .write_message(a, 0, |buf| {
                buf.extend_from_slice(b"half");
                Err("refused")
            })
            .is_err());
        w.attach(5, 6, "plan.json", "application/json", b"{}")
            .unwrap();
        w.finish().unwrap()
    }

    #[test]
    fn files_read_back_with_the_mcap_crate_summary_and_indexes() {
        for (slice, chunk) in [(0, 1 << 20), (1024, 8 * 1024), (4096, 1 << 20)] {
            let bytes = file(slice, chunk);
            let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
            let stats = summary.stats.as_ref().unwrap();
            assert_eq!(stats.message_count, 2001);
            assert_eq!(summary.channels.len(), 2);
            assert_eq!(summary.metadata_indexes.len(), 1);
            assert_eq!(summary.attachment_indexes.len(), 1);
            if chunk < (1 << 20) {
                assert!(summary.chunk_indexes.len() > 2, "{slice} {chunk}");
            }
            // Indexed: every chunk's messages through its message indexes.
            let mut indexed = 0;
            for ci in &summary.chunk_indexes {
                let idx = summary.read_message_indexes(&bytes, ci).unwrap();
                for entries in idx.values() {
                    for e in entries {
                        let m = summary.seek_message(&bytes, ci, e).unwrap();
                        assert_eq!(m.log_time, e.log_time);
                        indexed += 1;
                    }
                }
            }
            assert_eq!(indexed, 2001);
            // Linear: in order, with the data they were given.
            let msgs: Vec<_> = mcap::MessageStream::new(&bytes)
                .unwrap()
                .map(|m| m.unwrap())
                .collect();
            assert_eq!(msgs.len(), 2001);
            assert_eq!(&msgs[0].data[..], &br#"{"i":0,"pad":""}"#[..]);
            assert!(msgs.iter().all(|m| !m.data.starts_with(b"half")));
            assert_eq!(msgs[700].channel.topic, "/b");
        }
    }
}
