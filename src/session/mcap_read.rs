//! A bounded MCAP reader: every length in the file is checked against the bytes it can
//! stand for before anything is allocated, a chunk whose bytes do not check (its CRC, its
//! compression, a record inside it) is skipped and counted, and the walk reads on at the
//! next record. It reads the file as a stream (a few chunks in memory at a time: a thread
//! reads and uncompresses them ahead of the one whose records are being delivered).
//!
//! Why not the `mcap` crate's reader: in 0.26 a single flipped bit in a length field makes it
//! allocate exabytes (an abort, not an error), and it stops at the first bad chunk, so one
//! damaged chunk hides the rest of a finished file. The crate still writes our sessions.
//!
//! The records read are those of the MCAP specification (<https://mcap.dev/spec>): opcode
//! (1 byte), length (u64 LE), body; strings `u32` length + UTF-8; maps `u32` byte length +
//! entries. Others are passed over by their length.

use std::collections::{BTreeMap, BTreeSet};
use std::io::{BufReader, Read, Seek, SeekFrom};

/// The 8 bytes an MCAP file starts and ends with.
pub const MAGIC: &[u8; 8] = b"\x89MCAP0\r\n";

/// Largest uncompressed chunk read, bytes: 256 MiB (writers close chunks at a few MiB).
pub const MAX_CHUNK_BYTES: u64 = 256 << 20;

const OP_FOOTER: u8 = 0x02;
const OP_SCHEMA: u8 = 0x03;
const OP_CHANNEL: u8 = 0x04;
const OP_MESSAGE: u8 = 0x05;
const OP_CHUNK: u8 = 0x06;
const OP_MESSAGE_INDEX: u8 = 0x07;
const OP_METADATA: u8 = 0x0C;
const OP_DATA_END: u8 = 0x0F;

/// A chunk record's fixed part before its compression string: start, end, size, CRC.
const CHUNK_FIXED: u64 = 8 + 8 + 8 + 4;

/// One record of interest, its bytes borrowed from the walk's buffer.
#[derive(Debug)]
pub enum Rec<'a> {
    /// A schema: id, name, encoding, its data.
    Schema {
        /// Schema id (0 is none).
        id: u16,
        /// Schema name.
        name: String,
        /// Schema encoding (`jsonschema`).
        encoding: String,
        /// The schema itself.
        data: &'a [u8],
    },
    /// A channel (each id given once, the first seen: the summary's copy comes first).
    Channel {
        /// Channel id.
        id: u16,
        /// Its schema's id.
        schema_id: u16,
        /// Topic name.
        topic: String,
        /// Message encoding (`json`).
        message_encoding: String,
        /// Channel metadata.
        metadata: BTreeMap<String, String>,
    },
    /// A metadata record.
    Metadata {
        /// Record name.
        name: String,
        /// Its key-value pairs.
        metadata: BTreeMap<String, String>,
    },
    /// A message.
    Message {
        /// Its channel.
        channel_id: u16,
        /// The writer's sequence number.
        sequence: u32,
        /// Log time, ns.
        log_time: u64,
        /// Publish time, ns.
        publish_time: u64,
        /// The message's bytes.
        data: &'a [u8],
    },
    /// A chunk (good or skipped) has been read up to this byte of the file.
    Progress {
        /// Bytes of the file read so far.
        done: u64,
        /// The file's size in bytes.
        total: u64,
    },
}

/// How a walk ended.
#[derive(Debug, Default, Clone)]
pub struct WalkEnd {
    /// Whether the file had its footer (it was finished).
    pub finished: bool,
    /// Why the walk stopped before the end of the file, if it did (a record cut short: an
    /// unfinished file's last chunk).
    pub stopped_at: Option<String>,
    /// Damaged parts skipped, each with its byte offset and what was wrong.
    pub skipped: Vec<String>,
}

type Visit<'f> = dyn FnMut(Rec<'_>) -> Result<(), String> + 'f;

/// Chunks read and uncompressed ahead of the one being delivered.
const CHUNKS_AHEAD: usize = 2;

/// Walks every record of the MCAP stream `file` of `total` bytes in order, the contents of
/// its chunks in place of the chunks, and the summary's schemas and channels first.
/// A thread reads the file and uncompresses its chunks a few ahead while this one parses
/// and delivers the records of the chunk before (zstd was a third of reading a session).
/// Errors: not MCAP at all, an I/O error, or `visit`'s own error (which ends the walk).
pub fn walk<R: Read + Seek + Send>(
    file: R,
    total: u64,
    visit: &mut Visit<'_>,
) -> Result<WalkEnd, String> {
    let mut r = BufReader::with_capacity(1 << 16, file);
    let mut magic = [0u8; 8];
    if total < 8 || r.read_exact(&mut magic).is_err() || &magic != MAGIC {
        return Err("not an MCAP file (it does not start with the MCAP magic bytes)".into());
    }
    let mut d = Deliverer {
        schemas: BTreeSet::new(),
        channels: BTreeSet::new(),
        skipped: Vec::new(),
    };
    let mut reader = Reader {
        r,
        total,
        body: Vec::new(),
        finished: false,
        stopped_at: None,
    };
    reader.summary(&mut d, visit)?;
    reader
        .r
        .seek(SeekFrom::Start(8))
        .map_err(|e| e.to_string())?;
    std::thread::scope(|s| {
        let (tx, items) = std::sync::mpsc::sync_channel(CHUNKS_AHEAD);
        let (free, free_rx) = std::sync::mpsc::channel::<Vec<u8>>();
        let reading = s.spawn(move || {
            if let Err(e) = reader.records(8, &tx, &free_rx) {
                // Unless the walk stopped listening (then it has its own reason).
                let _ = tx.send(Err(e));
            }
            (reader.finished, reader.stopped_at)
        });
        // Returning early drops `items`, which ends the reading thread at its next send.
        for item in &items {
            match item? {
                Item::Record { at, op, body } => match parse(op, &body) {
                    Ok(Some(rec)) => d.deliver(rec, visit)?,
                    Ok(None) => {}
                    Err(e) => d.skipped.push(format!("record at byte {at}: {e}")),
                },
                Item::Chunk {
                    at,
                    end,
                    opened,
                    records,
                } => {
                    d.chunk(at, opened, &records, visit)?;
                    visit(Rec::Progress { done: end, total })?;
                    let _ = free.send(records);
                }
                Item::Skipped(why) => d.skipped.push(why),
            }
        }
        let (finished, stopped_at) = reading
            .join()
            .map_err(|_| "the thread reading the file failed".to_string())?;
        Ok(WalkEnd {
            finished,
            stopped_at,
            skipped: d.skipped,
        })
    })
}

/// What the reading thread hands over, in the file's order.
enum Item {
    /// A top-level record other than a chunk (schema, channel, metadata, message): its byte
    /// offset, opcode and body.
    Record { at: u64, op: u8, body: Vec<u8> },
    /// A chunk record at byte `at`, ending at byte `end`: its records uncompressed (or why
    /// they could not be: `Err`; or that their CRC does not match: `Ok(Some)`).
    Chunk {
        at: u64,
        end: u64,
        opened: Result<Option<String>, String>,
        records: Vec<u8>,
    },
    /// A damaged part passed over.
    Skipped(String),
}

/// Where the items go; a send that fails (the walk stopped listening) ends the reading.
type Items = std::sync::mpsc::SyncSender<Result<Item, String>>;

/// The reading side: the file's top-level records in order, damaged framing skipped.
struct Reader<R> {
    r: BufReader<R>,
    total: u64,
    /// The current top-level record's body.
    body: Vec<u8>,
    /// Whether the footer was read.
    finished: bool,
    /// Why the reading stopped before the end of the file, if it did.
    stopped_at: Option<String>,
}

/// The delivering side: records parsed and passed on, each schema and channel id once.
struct Deliverer {
    schemas: BTreeSet<u16>,
    channels: BTreeSet<u16>,
    skipped: Vec<String>,
}

/// Sends `item` on; `Err` (empty) when the walk stopped listening.
fn send(out: &Items, item: Item) -> Result<(), String> {
    out.send(Ok(item)).map_err(|_| String::new())
}

impl<R: Read + Seek> Reader<R> {
    /// The schemas and channels of a finished file's summary, so a damaged chunk that held
    /// a channel's first record does not orphan its messages. Any fault: nothing from here.
    fn summary(&mut self, d: &mut Deliverer, visit: &mut Visit<'_>) -> Result<(), String> {
        let Some(footer_at) = self.total.checked_sub(8 + 9 + 20) else {
            return Ok(());
        };
        let mut tail = [0u8; 37];
        if self.r.seek(SeekFrom::Start(footer_at)).is_err() || self.r.read_exact(&mut tail).is_err()
        {
            return Ok(());
        }
        if tail[0] != OP_FOOTER || u64_at(&tail, 1) != 20 || &tail[29..] != MAGIC {
            return Ok(());
        }
        let start = u64_at(&tail, 9);
        if start < 8 || start >= footer_at || footer_at - start > MAX_CHUNK_BYTES {
            return Ok(());
        }
        let mut summary = vec![0u8; (footer_at - start) as usize];
        if self.r.seek(SeekFrom::Start(start)).is_err() || self.r.read_exact(&mut summary).is_err()
        {
            return Ok(());
        }
        // The footer's CRC covers the summary and the footer up to the CRC itself.
        let crc = u32::from_le_bytes([tail[25], tail[26], tail[27], tail[28]]);
        if crc != 0 {
            let mut h = crc32fast::Hasher::new();
            h.update(&summary);
            h.update(&tail[..25]);
            if h.finalize() != crc {
                d.skipped
                    .push(format!("summary at byte {start}: its CRC does not match"));
                return Ok(());
            }
        }
        let mut found = Vec::new();
        let mut c = Cur::new(&summary);
        while let Some((op, body)) = c.record() {
            if op == OP_SCHEMA || op == OP_CHANNEL {
                match parse(op, body) {
                    Ok(Some(rec)) => found.push(rec),
                    _ => return Ok(()),
                }
            }
        }
        for rec in found {
            d.deliver(rec, visit)?;
        }
        Ok(())
    }

    /// The top-level records from byte `at` (just past the magic) to the end, onto `out`
    /// (chunks uncompressed into buffers from `free`, or new ones).
    fn records(
        &mut self,
        mut at: u64,
        out: &Items,
        free: &std::sync::mpsc::Receiver<Vec<u8>>,
    ) -> Result<(), String> {
        loop {
            let left = self.total - at;
            if left == 8 || left == 0 {
                return Ok(()); // the end magic, or a file cut exactly between records
            }
            let mut head = [0u8; 9];
            if left < 9 || self.r.read_exact(&mut head).is_err() {
                self.stopped_at = Some(format!("a record cut short at byte {at}"));
                return Ok(());
            }
            let (op, len) = (head[0], u64_at(&head, 1));
            let step = if !(0x01..=0x0F).contains(&op) {
                // Not an opcode of the specification: the bytes before were misframed.
                Step::Lost(format!("no record at byte {at} (opcode {op:#04x})"))
            } else if len > left - 9 {
                // Either the file ends inside this record (it was not finished) or its
                // length is damaged.
                Step::Lost(format!(
                    "a record at byte {at} claims {len} bytes, {} left",
                    left - 9
                ))
            } else {
                self.record(at, op, len, out, free)?
            };
            at = match step {
                Step::Next => at + 9 + len,
                Step::Cut => {
                    self.stopped_at = Some(format!("a record at byte {at} cut short"));
                    return Ok(());
                }
                // Read on at the next chunk, if there is one; else the file ends here.
                Step::Lost(why) => match self.next_chunk(at + 1)? {
                    Some(next) => {
                        let why = format!("{why}; {} bytes skipped to the next chunk", next - at);
                        send(out, Item::Skipped(why))?;
                        self.r
                            .seek(SeekFrom::Start(next))
                            .map_err(|e| e.to_string())?;
                        next
                    }
                    None => {
                        self.stopped_at = Some(why);
                        return Ok(());
                    }
                },
            };
        }
    }

    /// One top-level record (opcode `op`, `len` bytes of body, at byte `at`), its header
    /// read and its length within the file.
    fn record(
        &mut self,
        at: u64,
        op: u8,
        len: u64,
        out: &Items,
        free: &std::sync::mpsc::Receiver<Vec<u8>>,
    ) -> Result<Step, String> {
        let wanted = matches!(
            op,
            OP_CHUNK
                | OP_METADATA
                | OP_SCHEMA
                | OP_CHANNEL
                | OP_MESSAGE
                | OP_FOOTER
                | OP_MESSAGE_INDEX
        );
        if !wanted {
            self.r
                .seek_relative(len as i64)
                .map_err(|e| e.to_string())?;
            return Ok(Step::Next);
        }
        self.body.clear();
        self.body.resize(len as usize, 0);
        if self.r.read_exact(&mut self.body).is_err() {
            return Ok(Step::Cut);
        }
        match op {
            OP_FOOTER => self.finished = true,
            OP_CHUNK => {
                if !chunk_framed(&self.body) {
                    // Its length disagrees with its own fields: the length is damaged, so
                    // the next record is not where it says.
                    return Ok(Step::Lost(format!(
                        "chunk at byte {at}: its lengths disagree"
                    )));
                }
                let mut records = free.try_recv().unwrap_or_default();
                let opened = open_chunk(&self.body, &mut records);
                let end = at + 9 + len;
                send(
                    out,
                    Item::Chunk {
                        at,
                        end,
                        opened,
                        records,
                    },
                )?;
            }
            OP_MESSAGE_INDEX => {
                // One follows each chunk; a chunk whose opcode was damaged into this one
                // would otherwise vanish without a count.
                if !message_index_framed(&self.body) {
                    let why = format!("record at byte {at}: not a message index ({len} bytes)");
                    send(out, Item::Skipped(why))?;
                }
            }
            _ => {
                let body = std::mem::take(&mut self.body);
                send(out, Item::Record { at, op, body })?;
            }
        }
        Ok(Step::Next)
    }

    /// The offset of the next plausible chunk record or data-end record at or after byte
    /// `from` (a damaged length skipped), `None` if there is none.
    fn next_chunk(&mut self, from: u64) -> Result<Option<u64>, String> {
        const WINDOW: usize = 1 << 20;
        const OVERLAP: usize = 64;
        let mut buf = vec![0u8; WINDOW + OVERLAP];
        let mut base = from;
        while base < self.total {
            let want = ((self.total - base) as usize).min(buf.len());
            self.r
                .seek(SeekFrom::Start(base))
                .map_err(|e| e.to_string())?;
            self.r
                .read_exact(&mut buf[..want])
                .map_err(|e| e.to_string())?;
            let scan = if want == buf.len() { WINDOW } else { want };
            for i in 0..scan {
                if plausible_record(&buf[i..want], self.total - (base + i as u64)) {
                    return Ok(Some(base + i as u64));
                }
            }
            base += WINDOW as u64;
        }
        Ok(None)
    }
}

impl Deliverer {
    /// The chunk at byte `at`, as [`open_chunk`] left it in `records`: its records delivered
    /// up to the first that does not parse.
    fn chunk(
        &mut self,
        at: u64,
        opened: Result<Option<String>, String>,
        records: &[u8],
        visit: &mut Visit<'_>,
    ) -> Result<(), String> {
        match opened {
            Err(e) => {
                self.skipped.push(format!("chunk at byte {at}: {e}"));
                return Ok(());
            }
            // Its bytes are damaged somewhere, but one flipped bit spoils one record, not
            // 0.5 s of them: the records are read, each checked on its own (their lengths
            // here, a link read's frames by the protocol's CRC when it is decoded again).
            Ok(Some(crc)) => self.skipped.push(format!(
                "chunk at byte {at}: {crc}; its records read, each checked on its own"
            )),
            Ok(None) => {}
        }
        let mut c = Cur::new(records);
        let mut fault = None;
        loop {
            let from = c.pos;
            let Some((op, rbody)) = c.record() else {
                if c.pos < records.len() {
                    fault = Some(format!("a record at chunk byte {from} runs past the chunk"));
                }
                break;
            };
            match parse(op, rbody) {
                Ok(Some(rec)) => self.deliver(rec, visit)?,
                Ok(None) => {}
                Err(e) => {
                    fault = Some(format!("record at chunk byte {from}: {e}"));
                    break;
                }
            }
        }
        if let Some(f) = fault {
            self.skipped.push(format!(
                "chunk at byte {at}: {f}; the rest of the chunk skipped"
            ));
        }
        Ok(())
    }

    /// Passes `rec` on, each schema and channel id once.
    fn deliver(&mut self, rec: Rec<'_>, visit: &mut Visit<'_>) -> Result<(), String> {
        let first = match &rec {
            Rec::Schema { id, .. } => self.schemas.insert(*id),
            Rec::Channel { id, .. } => self.channels.insert(*id),
            _ => true,
        };
        if first { visit(rec) } else { Ok(()) }
    }
}

/// Checks the chunk record `body` and leaves its records, uncompressed, in `out`; `Some`
/// says that their CRC does not match (they are there but damaged).
fn open_chunk(body: &[u8], out: &mut Vec<u8>) -> Result<Option<String>, String> {
    let mut c = Cur::new(body);
    c.skip(16, "message times")?;
    let size = c.u64("uncompressed_size")?;
    let crc = c.u32("uncompressed_crc")?;
    let compression = c.string("compression")?;
    let compressed = c.u64("records length")?;
    if compressed != c.left() as u64 {
        return Err(format!(
            "its records claim {compressed} bytes where the record holds {}",
            c.left()
        ));
    }
    if size > MAX_CHUNK_BYTES {
        return Err(format!(
            "uncompressed size {size} bytes is over the {MAX_CHUNK_BYTES} read"
        ));
    }
    let data = c.rest();
    out.clear();
    match compression.as_str() {
        "" => {
            if size != data.len() as u64 {
                return Err(format!(
                    "uncompressed size {size} bytes, but {} bytes stored",
                    data.len()
                ));
            }
            out.extend_from_slice(data);
        }
        "zstd" => {
            out.reserve_exact(size as usize);
            let n = zstd::bulk::Decompressor::new()
                .and_then(|mut d| d.decompress_to_buffer(data, out))
                .map_err(|e| format!("zstd: {e}"))?;
            if n as u64 != size {
                return Err(format!("uncompressed to {n} bytes where it claims {size}"));
            }
        }
        other => return Err(format!("compression {other:?} is not read here")),
    }
    if crc != 0 {
        let got = crc32fast::hash(out);
        if got != crc {
            return Ok(Some(format!(
                "CRC {got:#010x} of its records, {crc:#010x} recorded"
            )));
        }
    }
    Ok(None)
}

/// Whether `b` (the file from some byte on, `left` bytes to its end) starts a record a
/// writer would write there: a chunk whose lengths agree, or the data-end record.
fn plausible_record(b: &[u8], left: u64) -> bool {
    if b.len() >= 13 && b[0] == OP_DATA_END && u64_at(b, 1) == 4 {
        return true;
    }
    if b.len() < 9 + CHUNK_FIXED as usize + 4 || b[0] != OP_CHUNK {
        return false;
    }
    let len = u64_at(b, 1);
    if len > left.saturating_sub(9) {
        return false;
    }
    let at = 9 + CHUNK_FIXED as usize;
    let clen = u32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]]) as usize;
    if clen > 8 || b.len() < at + 4 + clen + 8 {
        return false;
    }
    let name = &b[at + 4..at + 4 + clen];
    if !matches!(name, b"" | b"zstd" | b"lz4") {
        return false;
    }
    let records = u64_at(b, at + 4 + clen);
    Some(records) == len.checked_sub(CHUNK_FIXED + 4 + clen as u64 + 8)
}

/// What comes after a top-level record.
enum Step {
    /// The next record, where this one's length says.
    Next,
    /// The file ends inside this record.
    Cut,
    /// This record's framing is damaged (why): the next is found by its shape.
    Lost(String),
}

/// Whether a message index record's body agrees with its own length field (channel id,
/// then a byte length of 16-byte entries).
fn message_index_framed(b: &[u8]) -> bool {
    let n = b.len();
    n >= 6
        && u64::from(u32::from_le_bytes([b[2], b[3], b[4], b[5]])) == n as u64 - 6
        && (n - 6).is_multiple_of(16)
}

/// Whether a chunk record's body agrees with its own length fields.
fn chunk_framed(body: &[u8]) -> bool {
    let mut c = Cur::new(body);
    c.skip(CHUNK_FIXED, "").is_ok()
        && c.bytes32("").is_ok()
        && c.u64("").ok() == Some(c.left() as u64)
}

/// Parses a record body; `Ok(None)` for a record not read here.
fn parse(op: u8, body: &[u8]) -> Result<Option<Rec<'_>>, String> {
    let mut c = Cur::new(body);
    Ok(Some(match op {
        OP_SCHEMA => Rec::Schema {
            id: c.u16("schema id")?,
            name: c.string("schema name")?,
            encoding: c.string("schema encoding")?,
            data: c.bytes32("schema data")?,
        },
        OP_CHANNEL => Rec::Channel {
            id: c.u16("channel id")?,
            schema_id: c.u16("schema id")?,
            topic: c.string("topic")?,
            message_encoding: c.string("message encoding")?,
            metadata: c.map("channel metadata")?,
        },
        OP_METADATA => Rec::Metadata {
            name: c.string("metadata name")?,
            metadata: c.map("metadata")?,
        },
        OP_MESSAGE => Rec::Message {
            channel_id: c.u16("channel id")?,
            sequence: c.u32("sequence")?,
            log_time: c.u64("log time")?,
            publish_time: c.u64("publish time")?,
            data: c.rest(),
        },
        _ => return Ok(None),
    }))
}

fn u64_at(b: &[u8], at: usize) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[at..at + 8]);
    u64::from_le_bytes(a)
}

/// A cursor over a record's bytes: every read checked against what is left.
struct Cur<'a> {
    b: &'a [u8],
    pos: usize,
}

impl<'a> Cur<'a> {
    fn new(b: &'a [u8]) -> Self {
        Cur { b, pos: 0 }
    }

    fn left(&self) -> usize {
        self.b.len() - self.pos
    }

    fn take(&mut self, n: u64, what: &str) -> Result<&'a [u8], String> {
        if n > self.left() as u64 {
            return Err(format!(
                "{what}: {n} bytes claimed, {} left in the record",
                self.left()
            ));
        }
        let s = &self.b[self.pos..self.pos + n as usize];
        self.pos += n as usize;
        Ok(s)
    }

    fn skip(&mut self, n: u64, what: &str) -> Result<(), String> {
        self.take(n, what).map(|_| ())
    }

    fn u16(&mut self, what: &str) -> Result<u16, String> {
        let b = self.take(2, what)?;
        Ok(u16::from_le_bytes([b[0], b[1]]))
    }

    fn u32(&mut self, what: &str) -> Result<u32, String> {
        let b = self.take(4, what)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    fn u64(&mut self, what: &str) -> Result<u64, String> {
        Ok(u64_at(self.take(8, what)?, 0))
    }

    fn bytes32(&mut self, what: &str) -> Result<&'a [u8], String> {
        let n = self.u32(what)?;
        self.take(u64::from(n), what)
    }

    fn string(&mut self, what: &str) -> Result<String, String> {
        let b = self.bytes32(what)?;
        String::from_utf8(b.to_vec()).map_err(|_| format!("{what}: not UTF-8"))
    }

    fn map(&mut self, what: &str) -> Result<BTreeMap<String, String>, String> {
        let mut inner = Cur::new(self.bytes32(what)?);
        let mut m = BTreeMap::new();
        while inner.left() > 0 {
            let k = inner.string(what)?;
            let v = inner.string(what)?;
            m.insert(k, v);
        }
        Ok(m)
    }

    fn rest(&mut self) -> &'a [u8] {
        let s = &self.b[self.pos..];
        self.pos = self.b.len();
        s
    }

    /// The next record (opcode, body) if a whole one is left.
    fn record(&mut self) -> Option<(u8, &'a [u8])> {
        if self.left() < 9 {
            return None;
        }
        let op = self.b[self.pos];
        let len = u64_at(self.b, self.pos + 1);
        if len > (self.left() - 9) as u64 {
            return None;
        }
        let body = &self.b[self.pos + 9..self.pos + 9 + len as usize];
        self.pos += 9 + len as usize;
        Some((op, body))
    }
}
