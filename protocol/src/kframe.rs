//! SocketCAN frames as the kernel hands them over, without I/O: the SocketCAN transport
//! passes each frame it reads to the codecs as one fixed-size record (and takes frames to
//! send the same way), so the CAN decoder gets the kernel's frames themselves, with their
//! receive times, and nothing is turned into text.
//!
//! A record is linux/can.h's `struct can_frame` (16 bytes: `can_id` little endian with the
//! `CAN_EFF_FLAG` 0x8000_0000, `CAN_RTR_FLAG` 0x4000_0000 and `CAN_ERR_FLAG` 0x2000_0000
//! bits, `len`, 3 pad bytes, 8 data bytes) followed by the kernel receive time (`i64`
//! little endian, ns since the UNIX epoch, 0 when unknown): [`RECORD_LEN`] bytes.

use super::can::CanFrame;

/// Bytes of one record: a `struct can_frame` and the receive time.
pub const RECORD_LEN: usize = 24;
/// `can_id` bit of a 29-bit identifier.
pub const CAN_EFF_FLAG: u32 = 0x8000_0000;
/// `can_id` bit of a remote transmission request.
pub const CAN_RTR_FLAG: u32 = 0x4000_0000;
/// `can_id` bit of an error frame (the error class is in the other bits).
pub const CAN_ERR_FLAG: u32 = 0x2000_0000;

/// A frame off (or onto) the bus.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KernelFrame {
    /// A data or remote frame.
    Data(CanFrame),
    /// A controller error frame (linux/can/error.h).
    Error {
        /// Error class bits (`CAN_ERR_*`, without `CAN_ERR_FLAG`).
        class: u32,
        /// The error frame's data bytes.
        data: [u8; 8],
    },
}

impl KernelFrame {
    /// The `can_id` word (identifier and flag bits) of the frame.
    pub fn can_id(&self) -> u32 {
        match self {
            KernelFrame::Data(f) => {
                f.id | if f.extended { CAN_EFF_FLAG } else { 0 }
                    | if f.remote { CAN_RTR_FLAG } else { 0 }
            }
            KernelFrame::Error { class, .. } => CAN_ERR_FLAG | (class & 0x1FFF_FFFF),
        }
    }
}

/// Appends the record of `f`, received at `time_ns` (UNIX ns; `None`: unknown), to `out`.
pub fn write(f: &KernelFrame, time_ns: Option<i64>, out: &mut Vec<u8>) {
    let (len, data) = match f {
        KernelFrame::Data(d) => (d.len, d.data),
        KernelFrame::Error { data, .. } => (8, *data),
    };
    out.extend_from_slice(&f.can_id().to_le_bytes());
    out.extend_from_slice(&[len, 0, 0, 0]);
    out.extend_from_slice(&data);
    out.extend_from_slice(&time_ns.unwrap_or(0).to_le_bytes());
}

/// A record that does not hold a frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RecordError {
    /// Stream offset of the record, bytes.
    pub offset: u64,
    /// What is wrong with it.
    pub reason: &'static str,
}

/// One record: the frame, or why it is not one.
pub type Record = Result<(KernelFrame, Option<i64>), RecordError>;

/// Decodes one record (exactly [`RECORD_LEN`] bytes at stream offset `offset`).
pub fn read(r: &[u8; RECORD_LEN], offset: u64) -> Record {
    let word = |i: usize| [r[i], r[i + 1], r[i + 2], r[i + 3]];
    let can_id = u32::from_le_bytes(word(0));
    let len = r[4];
    let mut data = [0u8; 8];
    data.copy_from_slice(&r[8..16]);
    let mut t = [0u8; 8];
    t.copy_from_slice(&r[16..24]);
    let time_ns = Some(i64::from_le_bytes(t)).filter(|&t| t != 0);
    let err = |reason| Err(RecordError { offset, reason });
    if can_id & CAN_ERR_FLAG != 0 {
        let class = can_id & 0x1FFF_FFFF;
        return Ok((KernelFrame::Error { class, data }, time_ns));
    }
    if len > 8 {
        return err("DLC over 8");
    }
    let extended = can_id & CAN_EFF_FLAG != 0;
    let remote = can_id & CAN_RTR_FLAG != 0;
    let id = can_id & if extended { 0x1FFF_FFFF } else { 0x7FF };
    if id != can_id & 0x1FFF_FFFF {
        return err("standard identifier over 11 bits");
    }
    if remote {
        data = [0; 8];
    } else {
        data[usize::from(len)..].fill(0);
    }
    let f = CanFrame {
        id,
        extended,
        remote,
        len,
        data,
    };
    Ok((KernelFrame::Data(f), time_ns))
}

/// Records from a byte stream in any chunking.
#[derive(Debug, Default)]
pub struct RecordReader {
    buf: Vec<u8>,
    /// Stream offset of `buf[0]`, bytes.
    offset: u64,
    /// Stream offset of the record [`poll`](RecordReader::poll) last returned, bytes.
    pub last_offset: u64,
}

impl RecordReader {
    /// An empty reader at offset 0.
    pub fn new() -> RecordReader {
        RecordReader::default()
    }

    /// Bytes received.
    pub fn push(&mut self, bytes: &[u8]) {
        self.buf.extend_from_slice(bytes);
    }

    /// The next whole record, or `None` when more bytes are needed.
    pub fn poll(&mut self) -> Option<Record> {
        let r: [u8; RECORD_LEN] = self.buf.get(..RECORD_LEN)?.try_into().ok()?;
        self.last_offset = self.offset;
        self.buf.drain(..RECORD_LEN);
        self.offset += RECORD_LEN as u64;
        Some(read(&r, self.last_offset))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_round_trip_in_any_chunking() {
        let frames = [
            (
                KernelFrame::Data(CanFrame::new(0x123, &[1, 2, 3]).unwrap()),
                Some(1_797_278_538_770_333_209),
            ),
            (
                KernelFrame::Data(CanFrame {
                    id: 0x1ABC_DEF0,
                    extended: true,
                    remote: true,
                    len: 4,
                    data: [0; 8],
                }),
                None,
            ),
            (
                KernelFrame::Error {
                    class: 0x40,
                    data: [0, 0, 0, 0, 0, 0, 0, 9],
                },
                Some(5),
            ),
        ];
        let mut wire = Vec::new();
        for (f, t) in &frames {
            write(f, *t, &mut wire);
        }
        assert_eq!(wire.len(), 3 * RECORD_LEN);
        // struct can_frame: can_id little endian with its flag bits.
        assert_eq!(
            &wire[24..28],
            &(0x1ABC_DEF0u32 | CAN_EFF_FLAG | CAN_RTR_FLAG).to_le_bytes()
        );
        let mut r = RecordReader::new();
        let mut got = Vec::new();
        for b in wire.chunks(7) {
            r.push(b);
            while let Some(rec) = r.poll() {
                got.push(rec.unwrap());
            }
        }
        assert_eq!(got, frames);
        assert_eq!(r.last_offset, 48);
    }

    #[test]
    fn a_bad_record_names_its_offset_and_the_next_one_reads() {
        let mut wire = Vec::new();
        let f = KernelFrame::Data(CanFrame::new(0x100, &[7]).unwrap());
        write(&f, None, &mut wire);
        wire[4] = 9;
        write(&f, None, &mut wire);
        wire[24..28].copy_from_slice(&0x800u32.to_le_bytes());
        write(&f, None, &mut wire);
        let mut r = RecordReader::new();
        r.push(&wire);
        assert_eq!(
            r.poll(),
            Some(Err(RecordError {
                offset: 0,
                reason: "DLC over 8"
            }))
        );
        assert_eq!(r.poll().unwrap().unwrap_err().offset, 24);
        assert_eq!(r.poll(), Some(Ok((f, None))));
        assert_eq!(r.poll(), None);
    }
}
