//! Writing BLF as CANoe does: classic frames as CAN_MESSAGE2, CAN FD frames
//! as CAN_FD_MESSAGE_64 (CAN_FD_MESSAGE on channels past 255), error frames as CAN_ERROR_EXT, in zlib containers
//! of 128 KiB, times in nanoseconds from the header's start.

use super::{object, BLF_EXT_ID, CONTAINER_BYTES, FD64_BRS, FD64_EDL, FD64_ESI, FILE_HEADER_BYTES, FILE_SIGNATURE};
use super::{FD_MSG_BRS, FD_MSG_EDL, FD_MSG_ESI, NO_COMPRESSION, ZLIB_DEFLATE};
use super::{MSG_FLAG_RTR, MSG_FLAG_TX, OBJECT_BASE_BYTES, OBJECT_HEADER_V1_BYTES, OBJECT_SIGNATURE, TIME_ONE_NANS};
use crate::candump::{CanId, Direction, LogFrame, Record, Timestamp, FD_FLAG_BRS, FD_FLAG_ESI, FD_LENGTHS};
use crate::lines::channel_of;
use std::collections::HashMap;
use std::io::{Seek, SeekFrom, Write};

/// The application id written: 0, unknown (python-can writes CANape's 5).
const APPLICATION_ID: u8 = 0;
/// The binary log format version written (python-can's: 2.6.8.1).
const BINLOG_VERSION: [u8; 4] = [2, 6, 8, 1];
/// Before 1990 a start is no wall-clock time (python-can's threshold): the
/// header's date is left zero and the objects' times count from the epoch.
const FIRST_DATE_NS: u128 = 631_152_000 * 1_000_000_000;

/// A record BLF cannot hold, or the file cannot be written.
#[derive(Debug, thiserror::Error)]
pub enum BlfWriteError {
    /// I/O.
    #[error(transparent)]
    Io(#[from] std::io::Error),
    /// The interface has no channel number.
    #[error("interface {0:?} has no BLF channel: name it canN or vcanN (channel N+1), or map it")]
    NoChannel(String),
    /// Before the measurement's start.
    #[error("a frame at {at_ns} ns is before the measurement's start at {start_ns} ns")]
    Earlier {
        /// The frame's time.
        at_ns: u128,
        /// The start.
        start_ns: u128,
    },
    /// A CAN XL frame (BLF's CAN XL objects are not written here).
    #[error("a CAN XL frame on {0} has no BLF form here")]
    Xl(String),
}

/// Writes records as BLF; [`BlfWriter::finish`] writes the header's counts.
#[derive(Debug)]
pub struct BlfWriter<W: Write + Seek> {
    out: W,
    /// Where the file starts in `out`.
    origin: u64,
    start_ns: u128,
    stop_ns: u128,
    /// Uncompressed objects of the next container.
    buf: Vec<u8>,
    objects: u32,
    uncompressed: u64,
    level: flate2::Compression,
    channels: HashMap<String, u16>,
}

/// The `SYSTEMTIME` of a time (UTC, ms), all zero before 1990.
fn systemtime(ns: u128) -> [u16; 8] {
    let Some(at) = (ns >= FIRST_DATE_NS)
        .then(|| i128::try_from(ns).ok().and_then(|n| time::OffsetDateTime::from_unix_timestamp_nanos(n).ok()))
        .flatten()
    else {
        return [0; 8];
    };
    [
        u16::try_from(at.year()).unwrap_or(0),
        u16::from(u8::from(at.month())),
        u16::from(at.weekday().number_days_from_sunday()),
        u16::from(at.day()),
        u16::from(at.hour()),
        u16::from(at.minute()),
        u16::from(at.second()),
        at.millisecond(),
    ]
}

impl<W: Write + Seek> BlfWriter<W> {
    /// A writer whose measurement starts at `start` (rounded down to the
    /// millisecond, the header's resolution); leaves room for the header.
    ///
    /// # Errors
    /// I/O errors.
    pub fn new(mut out: W, start: Timestamp) -> std::io::Result<Self> {
        let origin = out.stream_position()?;
        let ns = start.as_nanos();
        let start_ns = if ns >= FIRST_DATE_NS { ns / 1_000_000 * 1_000_000 } else { 0 };
        out.write_all(&[0; FILE_HEADER_BYTES])?;
        Ok(Self {
            out,
            origin,
            start_ns,
            stop_ns: start_ns,
            buf: Vec::with_capacity(CONTAINER_BYTES + 256),
            objects: 0,
            uncompressed: FILE_HEADER_BYTES as u64,
            level: flate2::Compression::default(),
            channels: HashMap::new(),
        })
    }

    /// Names the channel of interfaces not called `canN` or `vcanN`.
    #[must_use]
    pub fn with_channels(mut self, channels: HashMap<String, u16>) -> Self {
        self.channels = channels;
        self
    }

    /// zlib's level, 0 (containers stored uncompressed) to 9; 6 by default.
    #[must_use]
    pub fn with_level(mut self, level: u32) -> Self {
        self.level = flate2::Compression::new(level.min(9));
        self
    }

    /// Writes one record.
    ///
    /// # Errors
    /// [`BlfWriteError`].
    pub fn write(&mut self, r: &Record) -> Result<(), BlfWriteError> {
        let channel = self
            .channels
            .get(&r.interface)
            .copied()
            .or_else(|| channel_of(&r.interface).and_then(|c| u16::try_from(c).ok()))
            .ok_or_else(|| BlfWriteError::NoChannel(r.interface.clone()))?;
        let at_ns = r.timestamp.as_nanos();
        let rel = at_ns.checked_sub(self.start_ns).ok_or(BlfWriteError::Earlier { at_ns, start_ns: self.start_ns })?;
        let rel = u64::try_from(rel).unwrap_or(u64::MAX);
        let tx = r.direction == Some(Direction::Tx);
        let raw_id = |id: &CanId| match id {
            CanId::Standard(v) => u32::from(*v),
            CanId::Extended(v) => v | BLF_EXT_ID,
        };
        let mut p = Vec::with_capacity(104);
        let kind = match &r.frame {
            LogFrame::Data { .. } | LogFrame::Remote { .. } => {
                let (id, dlc, data, rtr) = match &r.frame {
                    LogFrame::Data { id, data, len8_dlc } => {
                        (id, len8_dlc.unwrap_or(data.len().min(8) as u8), data.as_slice(), false)
                    }
                    LogFrame::Remote { id, len, len8_dlc } => (id, len8_dlc.unwrap_or(*len), &[][..], true),
                    _ => unreachable!("matched above"),
                };
                let flags = if tx { MSG_FLAG_TX } else { 0 } | if rtr { MSG_FLAG_RTR } else { 0 };
                p.extend_from_slice(&(channel).to_le_bytes());
                p.extend_from_slice(&[flags, dlc]);
                p.extend_from_slice(&raw_id(id).to_le_bytes());
                let mut d = [0_u8; 8];
                d[..data.len().min(8)].copy_from_slice(&data[..data.len().min(8)]);
                p.extend_from_slice(&d);
                // Frame length (ns), bit count and reserved: unknown here.
                p.extend_from_slice(&[0; 12]);
                object::CAN_MESSAGE2
            }
            LogFrame::Fd { id, flags, data } => {
                let dlc = FD_LENGTHS.iter().position(|&n| n == data.len()).unwrap_or(15) as u8;
                let fd_flags = FD64_EDL
                    | if flags & FD_FLAG_BRS != 0 { FD64_BRS } else { 0 }
                    | if flags & FD_FLAG_ESI != 0 { FD64_ESI } else { 0 };
                let Ok(channel) = u8::try_from(channel) else {
                    // CAN_FD_MESSAGE_64 has a byte for the channel: past 255, the older object.
                    let fd_flags = FD_MSG_EDL
                        | if flags & FD_FLAG_BRS != 0 { FD_MSG_BRS } else { 0 }
                        | if flags & FD_FLAG_ESI != 0 { FD_MSG_ESI } else { 0 };
                    p.extend_from_slice(&channel.to_le_bytes());
                    p.extend_from_slice(&[if tx { MSG_FLAG_TX } else { 0 }, dlc]);
                    p.extend_from_slice(&raw_id(id).to_le_bytes());
                    p.extend_from_slice(&[0; 5]); // frame length, bit count
                    p.extend_from_slice(&[fd_flags, data.len() as u8, 0, 0, 0, 0, 0]);
                    let mut d = [0_u8; 64];
                    d[..data.len()].copy_from_slice(data);
                    p.extend_from_slice(&d);
                    self.object(object::CAN_FD_MESSAGE, rel, &p)?;
                    self.stop_ns = self.stop_ns.max(at_ns);
                    return Ok(());
                };
                p.extend_from_slice(&[channel, dlc, data.len() as u8, 0]);
                p.extend_from_slice(&raw_id(id).to_le_bytes());
                p.extend_from_slice(&0_u32.to_le_bytes()); // frame length, ns
                p.extend_from_slice(&fd_flags.to_le_bytes());
                p.extend_from_slice(&[0; 16]); // bit timings, BRS and CRC offsets
                p.extend_from_slice(&0_u16.to_le_bytes()); // bit count
                p.extend_from_slice(&[u8::from(tx), 0]); // direction, extended data offset
                p.extend_from_slice(&0_u32.to_le_bytes()); // CRC
                p.extend_from_slice(data);
                object::CAN_FD_MESSAGE_64
            }
            LogFrame::Error { .. } => {
                p.extend_from_slice(&(channel).to_le_bytes());
                p.extend_from_slice(&[0; 30]);
                object::CAN_ERROR_EXT
            }
            LogFrame::Xl(_) => return Err(BlfWriteError::Xl(r.interface.clone())),
        };
        self.object(kind, rel, &p)?;
        self.stop_ns = self.stop_ns.max(at_ns);
        Ok(())
    }

    fn object(&mut self, kind: u32, rel_ns: u64, payload: &[u8]) -> std::io::Result<()> {
        let size = (OBJECT_HEADER_V1_BYTES + payload.len()) as u32;
        self.buf.extend_from_slice(&OBJECT_SIGNATURE);
        self.buf.extend_from_slice(&(OBJECT_HEADER_V1_BYTES as u16).to_le_bytes());
        self.buf.extend_from_slice(&1_u16.to_le_bytes());
        self.buf.extend_from_slice(&size.to_le_bytes());
        self.buf.extend_from_slice(&kind.to_le_bytes());
        self.buf.extend_from_slice(&TIME_ONE_NANS.to_le_bytes());
        self.buf.extend_from_slice(&[0; 4]); // client index, object version
        self.buf.extend_from_slice(&rel_ns.to_le_bytes());
        self.buf.extend_from_slice(payload);
        // Padding as Vector's tools write it: size mod 4 bytes.
        self.buf.extend(std::iter::repeat_n(0, size as usize % 4));
        self.objects += 1;
        while self.buf.len() >= CONTAINER_BYTES {
            self.container(CONTAINER_BYTES)?;
        }
        Ok(())
    }

    /// Writes the first `n` buffered bytes as one container (an object may
    /// continue in the next one, as in CANoe's files).
    fn container(&mut self, n: usize) -> std::io::Result<()> {
        let raw = &self.buf[..n];
        let (method, data) = if self.level.level() == 0 {
            (NO_COMPRESSION, raw.to_vec())
        } else {
            let mut z = flate2::write::ZlibEncoder::new(Vec::with_capacity(n / 2), self.level);
            z.write_all(raw)?;
            (ZLIB_DEFLATE, z.finish()?)
        };
        let size = (OBJECT_BASE_BYTES + 16 + data.len()) as u32;
        let mut head = Vec::with_capacity(32);
        head.extend_from_slice(&OBJECT_SIGNATURE);
        head.extend_from_slice(&(OBJECT_BASE_BYTES as u16).to_le_bytes());
        head.extend_from_slice(&1_u16.to_le_bytes());
        head.extend_from_slice(&size.to_le_bytes());
        head.extend_from_slice(&object::LOG_CONTAINER.to_le_bytes());
        head.extend_from_slice(&method.to_le_bytes());
        head.extend_from_slice(&[0; 6]);
        head.extend_from_slice(&(n as u32).to_le_bytes());
        head.extend_from_slice(&[0; 4]);
        self.out.write_all(&head)?;
        self.out.write_all(&data)?;
        self.out.write_all(&[0; 3][..size as usize % 4])?;
        self.uncompressed += 32 + n as u64;
        self.buf.drain(..n);
        Ok(())
    }

    /// Writes the last container and the header; the inner writer.
    ///
    /// # Errors
    /// I/O errors.
    pub fn finish(mut self) -> std::io::Result<W> {
        if !self.buf.is_empty() {
            self.container(self.buf.len())?;
        }
        let end = self.out.stream_position()?;
        let mut h = Vec::with_capacity(FILE_HEADER_BYTES);
        h.extend_from_slice(&FILE_SIGNATURE);
        h.extend_from_slice(&(FILE_HEADER_BYTES as u32).to_le_bytes());
        h.extend_from_slice(&[APPLICATION_ID, 0, 0, 0]);
        h.extend_from_slice(&BINLOG_VERSION);
        h.extend_from_slice(&(end - self.origin).to_le_bytes());
        h.extend_from_slice(&self.uncompressed.to_le_bytes());
        h.extend_from_slice(&self.objects.to_le_bytes());
        h.extend_from_slice(&0_u32.to_le_bytes()); // objects read
        for v in systemtime(self.start_ns).into_iter().chain(systemtime(self.stop_ns)) {
            h.extend_from_slice(&v.to_le_bytes());
        }
        h.resize(FILE_HEADER_BYTES, 0);
        self.out.seek(SeekFrom::Start(self.origin))?;
        self.out.write_all(&h)?;
        self.out.seek(SeekFrom::Start(end))?;
        self.out.flush()?;
        Ok(self.out)
    }
}
