//! Vector BLF, the binary log of CANoe, CANalyzer, Vector's loggers and
//! python-can.
//!
//! A file is a 144-byte header (`LOGG`: the writing application, the object
//! count, the measurement's start and stop as Windows `SYSTEMTIME`s in
//! milliseconds) and then objects (`LOBJ`), nearly all of them log
//! containers: zlib-deflated runs of further objects, 128 KiB each
//! uncompressed, an object straddling two containers where the cut falls.
//! Each object carries its time from the header's start, in 10 µs or in
//! nanoseconds.
//!
//! Vector publishes no specification; the layouts are those python-can 4.6
//! (`can/io/blf.py`) and Toby Lorenz' `vector_blf` library read and write.
//!
//! | object | type | read | written |
//! |---|---|---|---|
//! | CAN_MESSAGE | 1 | classic data and remote frames | |
//! | CAN_ERROR | 2 | an error frame | |
//! | CAN_ERROR_EXT | 73 | an error frame | error frames |
//! | CAN_MESSAGE2 | 86 | classic data and remote frames | classic frames |
//! | CAN_FD_MESSAGE | 100 | CAN FD and classic frames | |
//! | CAN_FD_MESSAGE_64 | 101 | CAN FD and classic frames | CAN FD frames |
//!
//! Other objects (application text, markers, statistics, LIN, Ethernet …)
//! are counted by type ([`BlfReader::other_objects`]). Channel N becomes
//! interface `can{N-1}` unless a name is given. An error frame's BLF details
//! (error code capture, bit position) have no SocketCAN error class: it is
//! read as an error frame of class 0 without data, as ASC's are. A file
//! holds nanoseconds: write → read gives every record back with its time to
//! the nanosecond, written with 9 digits.
//!
//! Memory stays bounded on any input: a container over
//! [`MAX_CONTAINER_BYTES`] (compressed or not) or an object over
//! [`MAX_OBJECT_BYTES`] is an error (or skipped), never allocated.

mod write;

pub use write::{BlfWriteError, BlfWriter};

use crate::candump::{CanId, Direction, LogFrame, Record, Timestamp, CAN_SFF_MASK, FD_FLAG_BRS, FD_FLAG_ESI};
use crate::candump::{FD_FLAG_FDF, FD_LENGTHS};
use crate::{LogError, OnError, MAX_KEPT};
use std::collections::{BTreeMap, HashMap};
use std::io::Read;

/// The file's signature.
pub const FILE_SIGNATURE: [u8; 4] = *b"LOGG";
/// Every object's signature.
pub const OBJECT_SIGNATURE: [u8; 4] = *b"LOBJ";
/// The file header's size as Vector's tools and python-can write it.
pub const FILE_HEADER_BYTES: usize = 144;
/// The object header's common part (signature, sizes, version, type).
pub const OBJECT_BASE_BYTES: usize = 16;
/// An object header of version 1 (flags, client, object version, time).
pub const OBJECT_HEADER_V1_BYTES: usize = 32;
/// The largest container read (compressed or uncompressed); Vector's tools
/// and python-can write 128 KiB.
pub const MAX_CONTAINER_BYTES: usize = 16 << 20;
/// The largest object read (a CAN FD frame is 112 bytes; an Ethernet frame
/// a few KiB).
pub const MAX_OBJECT_BYTES: usize = 1 << 20;
/// Bytes read at a time while looking for the next object after a broken one.
pub const RESYNC_BYTES: usize = 4096;
/// Uncompressed bytes per container written, as python-can's `BLFWriter`.
pub const CONTAINER_BYTES: usize = 128 * 1024;

/// Object types.
pub mod object {
    /// A classic CAN frame.
    pub const CAN_MESSAGE: u32 = 1;
    /// An error frame, channel only.
    pub const CAN_ERROR: u32 = 2;
    /// A log container.
    pub const LOG_CONTAINER: u32 = 10;
    /// Application text.
    pub const APP_TEXT: u32 = 65;
    /// An error frame with its details.
    pub const CAN_ERROR_EXT: u32 = 73;
    /// A classic CAN frame with its length in time and bits.
    pub const CAN_MESSAGE2: u32 = 86;
    /// A global marker.
    pub const GLOBAL_MARKER: u32 = 96;
    /// A CAN FD frame (or a classic one), 64 data bytes always.
    pub const CAN_FD_MESSAGE: u32 = 100;
    /// A CAN FD frame (or a classic one), its data as long as it is.
    pub const CAN_FD_MESSAGE_64: u32 = 101;
}

/// Object header flag: times count 10 µs.
pub const TIME_TEN_MICS: u32 = 0x1;
/// Object header flag: times count nanoseconds.
pub const TIME_ONE_NANS: u32 = 0x2;
/// An extended identifier's bit in a frame object's id.
pub const BLF_EXT_ID: u32 = 0x8000_0000;
/// Classic frame flags: sent (else received).
pub const MSG_FLAG_TX: u8 = 0x01;
/// Classic frame flags: a remote frame.
pub const MSG_FLAG_RTR: u8 = 0x80;
/// CAN_FD_MESSAGE's FD flags: the frame is CAN FD.
pub const FD_MSG_EDL: u8 = 0x1;
/// CAN_FD_MESSAGE's FD flags: bit rate switch.
pub const FD_MSG_BRS: u8 = 0x2;
/// CAN_FD_MESSAGE's FD flags: error state indicator.
pub const FD_MSG_ESI: u8 = 0x4;
/// CAN_FD_MESSAGE_64's flags: a remote frame.
pub const FD64_RTR: u32 = 0x0010;
/// CAN_FD_MESSAGE_64's flags: the frame is CAN FD.
pub const FD64_EDL: u32 = 0x1000;
/// CAN_FD_MESSAGE_64's flags: bit rate switch.
pub const FD64_BRS: u32 = 0x2000;
/// CAN_FD_MESSAGE_64's flags: error state indicator.
pub const FD64_ESI: u32 = 0x4000;
/// Container compression: none.
pub const NO_COMPRESSION: u16 = 0;
/// Container compression: zlib deflate.
pub const ZLIB_DEFLATE: u16 = 2;

/// What a BLF file's header says.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct FileHeader {
    /// The writing application's id (1 CANalyzer, 2 CANoe, 5 CANape …; 0 unknown).
    pub application: u8,
    /// The application's major, minor and build number.
    pub application_version: [u8; 3],
    /// The file's size, as written.
    pub file_bytes: u64,
    /// Objects, as written.
    pub objects: u32,
    /// The measurement's start, ns since the epoch (0 where the header has none).
    pub start_ns: u128,
    /// Its stop.
    pub stop_ns: u128,
}

/// An object that could not be read, and where.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("object {object} (in the container at byte {container_at} of the file): {reason}")]
pub struct ObjectError {
    /// 1-based object number (objects inside containers counted, not containers).
    pub object: usize,
    /// The file offset of the container (or top-level object) it came from.
    pub container_at: u64,
    /// What is wrong.
    pub reason: String,
}

/// Reads a BLF file's CAN frames as [`Record`]s, with their object numbers.
#[derive(Debug)]
pub struct BlfReader<R> {
    input: R,
    on_error: OnError,
    header: Option<FileHeader>,
    /// Bytes of `input` consumed.
    file_pos: u64,
    /// Bytes read back from the input during a resync, read again first.
    carry: Vec<u8>,
    /// The last top-level error left the file mid-object: resync first.
    lost: bool,
    /// Uncompressed objects not yet read, from `pos`.
    stream: Vec<u8>,
    pos: usize,
    /// Where each container's bytes begin in `stream`, and its file offset.
    origins: Vec<(usize, u64)>,
    eof: bool,
    done: bool,
    objects: usize,
    containers: usize,
    skipped: Vec<ObjectError>,
    skipped_count: usize,
    other: BTreeMap<u32, u64>,
    interfaces: HashMap<u16, String>,
}

/// One object's outcome.
enum Step {
    Frame(Record),
    Other,
    NeedMore,
    End,
    /// Why, where to go on from, and whether it was an object (counted).
    Bad(String, usize, bool),
}

fn u16_at(b: &[u8], k: usize) -> u16 {
    b.get(k..k + 2).map_or(0, |s| u16::from_le_bytes([s[0], s[1]]))
}

fn u32_at(b: &[u8], k: usize) -> u32 {
    b.get(k..k + 4).map_or(0, |s| u32::from_le_bytes([s[0], s[1], s[2], s[3]]))
}

fn u64_at(b: &[u8], k: usize) -> u64 {
    b.get(k..k + 8).map_or(0, |s| u64::from_le_bytes(s.try_into().unwrap_or([0; 8])))
}

fn find_signature(hay: &[u8]) -> Option<usize> {
    hay.windows(4).position(|w| w == OBJECT_SIGNATURE)
}

/// Nanoseconds since the epoch of a `SYSTEMTIME` (year, month, weekday, day,
/// hour, minute, second, ms); 0 for the all-zero one python-can writes for
/// times before 1990.
///
/// # Errors
/// Fields that are no date.
pub fn systemtime_ns(st: [u16; 8]) -> Result<u128, String> {
    if st == [0; 8] {
        return Ok(0);
    }
    let bad = || format!("start time {st:?} is no date");
    let month = time::Month::try_from(u8::try_from(st[1]).map_err(|_| bad())?).map_err(|_| bad())?;
    let date = time::Date::from_calendar_date(i32::from(st[0]), month, u8::try_from(st[3]).map_err(|_| bad())?)
        .map_err(|_| bad())?;
    let small = |v: u16| u8::try_from(v).map_err(|_| bad());
    let clock = time::Time::from_hms_milli(small(st[4])?, small(st[5])?, small(st[6])?, st[7]).map_err(|_| bad())?;
    u128::try_from(time::PrimitiveDateTime::new(date, clock).assume_utc().unix_timestamp_nanos()).map_err(|_| bad())
}

impl<R: Read> BlfReader<R> {
    /// A reader over `input`; the header is read with the first frame.
    pub fn new(input: R, on_error: OnError) -> Self {
        Self {
            input,
            on_error,
            header: None,
            file_pos: 0,
            carry: Vec::new(),
            lost: false,
            stream: Vec::new(),
            pos: 0,
            origins: Vec::new(),
            eof: false,
            done: false,
            objects: 0,
            containers: 0,
            skipped: Vec::new(),
            skipped_count: 0,
            other: BTreeMap::new(),
            interfaces: HashMap::new(),
        }
    }

    /// Names channel N's interface (the default is `can{N-1}`).
    #[must_use]
    pub fn with_interfaces(mut self, names: HashMap<u16, String>) -> Self {
        self.interfaces = names;
        self
    }

    /// The file's header, once read.
    #[must_use]
    pub fn header(&self) -> Option<&FileHeader> {
        self.header.as_ref()
    }

    /// Objects read (inside containers; containers themselves not counted).
    #[must_use]
    pub fn objects_read(&self) -> usize {
        self.objects
    }

    /// Log containers read.
    #[must_use]
    pub fn containers(&self) -> usize {
        self.containers
    }

    /// Objects that are not CAN frames, by type.
    #[must_use]
    pub fn other_objects(&self) -> &BTreeMap<u32, u64> {
        &self.other
    }

    /// The first [`MAX_KEPT`] objects skipped, with why.
    #[must_use]
    pub fn skipped(&self) -> &[ObjectError] {
        &self.skipped
    }

    /// Objects (or runs of unreadable bytes) skipped.
    #[must_use]
    pub fn skipped_count(&self) -> usize {
        self.skipped_count
    }

    fn error(&self, reason: String) -> ObjectError {
        let container_at = self.origins.iter().rev().find(|(s, _)| *s <= self.pos).map_or(self.file_pos, |o| o.1);
        ObjectError { object: self.objects + 1, container_at, reason }
    }

    /// Reads up to `buf.len()` bytes; fewer only at the end of the input.
    fn read_full(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let mut n = self.carry.len().min(buf.len());
        buf[..n].copy_from_slice(&self.carry[..n]);
        self.carry.drain(..n);
        while n < buf.len() {
            match self.input.read(&mut buf[n..]) {
                Ok(0) => break,
                Ok(k) => n += k,
                Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
                Err(e) => return Err(e),
            }
        }
        self.file_pos += n as u64;
        Ok(n)
    }

    fn read_header(&mut self) -> Result<FileHeader, LogError> {
        let mut h = [0_u8; 72];
        let n = self.read_full(&mut h).map_err(|source| LogError::Io { line: 0, source })?;
        let bad = |reason: String| LogError::Object(ObjectError { object: 0, container_at: 0, reason });
        if n < 72 || h[..4] != FILE_SIGNATURE {
            return Err(bad(format!(
                "no BLF file header: the file starts {:02X?}, not 'LOGG' and 72 bytes or more",
                &h[..n.min(8)]
            )));
        }
        let size = u32_at(&h, 4) as usize;
        if !(72..=4096).contains(&size) {
            return Err(bad(format!("file header of {size} bytes (72 to 4096 expected)")));
        }
        let mut rest = vec![0_u8; size - 72];
        if self.read_full(&mut rest).map_err(|source| LogError::Io { line: 0, source })? < rest.len() {
            return Err(bad("the file ends inside its header".into()));
        }
        let st = |k: usize| -> [u16; 8] { std::array::from_fn(|i| u16_at(&h, k + 2 * i)) };
        Ok(FileHeader {
            application: h[8],
            application_version: [h[9], h[10], h[11]],
            file_bytes: u64_at(&h, 16),
            objects: u32_at(&h, 32),
            start_ns: systemtime_ns(st(40)).map_err(bad)?,
            stop_ns: systemtime_ns(st(56)).unwrap_or(0),
        })
    }

    /// Reads the next top-level object into `stream`: a container's
    /// uncompressed bytes, or an object outside a container as it is.
    /// `false` at the end of the file.
    fn fill(&mut self) -> Result<bool, LogError> {
        let io = |source| LogError::Io { line: 0, source };
        let at = self.file_pos;
        let mut base = [0_u8; OBJECT_BASE_BYTES];
        let n = self.read_full(&mut base).map_err(io)?;
        if n == 0 || (n < OBJECT_BASE_BYTES && base[..n].iter().all(|&b| b == 0)) {
            return Ok(false);
        }
        let object = self.objects + 1;
        let fail = |reason: String| LogError::Object(ObjectError { object, container_at: at, reason });
        if n < OBJECT_BASE_BYTES {
            return Err(fail(format!("the file ends {n} bytes into an object header")));
        }
        self.lost = true;
        if base[..4] != OBJECT_SIGNATURE {
            // A resync looks for the next object from the byte after this one.
            self.carry.splice(0..0, base[1..].iter().copied());
            self.file_pos -= (OBJECT_BASE_BYTES - 1) as u64;
            return Err(fail(format!("{:02X?} where an object ('LOBJ') should start", &base[..4])));
        }
        let size = u32_at(&base, 8) as usize;
        let kind = u32_at(&base, 12);
        let limit = if kind == object::LOG_CONTAINER { MAX_CONTAINER_BYTES } else { MAX_OBJECT_BYTES };
        if !(OBJECT_BASE_BYTES..=limit).contains(&size) {
            self.carry.splice(0..0, base[4..].iter().copied());
            self.file_pos -= (OBJECT_BASE_BYTES - 4) as u64;
            return Err(fail(format!("object of type {kind} claims {size} bytes (16 to {limit} read)")));
        }
        self.lost = false;
        let mut body = vec![0_u8; size - OBJECT_BASE_BYTES];
        if self.read_full(&mut body).map_err(io)? < body.len() {
            return Err(fail(format!("the file ends inside an object of {size} bytes")));
        }
        // Padding as Vector's tools and python-can write it: size mod 4.
        let mut pad = [0_u8; 3];
        let pad = &mut pad[..size % 4];
        self.read_full(pad).map_err(io)?;
        if self.pos > 0 {
            self.stream.drain(..self.pos);
            self.origins.retain_mut(|(s, _)| {
                *s = s.saturating_sub(self.pos);
                true
            });
            self.pos = 0;
        }
        let start = self.stream.len();
        if kind == object::LOG_CONTAINER {
            self.containers += 1;
            let method = u16_at(&body, 0);
            let claimed = (u32_at(&body, 8) as usize).min(MAX_CONTAINER_BYTES);
            let data = body.get(16..).unwrap_or_default();
            match method {
                NO_COMPRESSION => self.stream.extend_from_slice(data),
                ZLIB_DEFLATE => {
                    // The claimed size is a hint, never trusted past a few containers.
                    self.stream.reserve(claimed.min(4 * CONTAINER_BYTES));
                    let mut z = flate2::read::ZlibDecoder::new(data).take(MAX_CONTAINER_BYTES as u64 + 1);
                    if let Err(e) = z.read_to_end(&mut self.stream) {
                        self.stream.truncate(start);
                        return Err(fail(format!("container does not inflate: {e}")));
                    }
                    if self.stream.len() - start > MAX_CONTAINER_BYTES {
                        self.stream.truncate(start);
                        return Err(fail(format!("container inflates past {MAX_CONTAINER_BYTES} bytes")));
                    }
                }
                m => return Err(fail(format!("container compressed by method {m} (0 and 2, zlib, are read)"))),
            }
        } else {
            self.stream.extend_from_slice(&base);
            self.stream.extend_from_slice(&body);
        }
        self.origins.retain(|(s, _)| *s > 0 || start == 0);
        self.origins.push((start, at));
        if self.origins.len() > 4 {
            self.origins.remove(0);
        }
        Ok(true)
    }

    /// Reads the object at `pos` of the stream.
    fn step(&mut self) -> Step {
        let s = &self.stream[self.pos..];
        // Up to 7 bytes of padding before an object (python-can's reader
        // looks as far).
        let Some(k) = find_signature(&s[..s.len().min(11)]) else {
            if s.len() < 11 && !self.eof {
                return Step::NeedMore;
            }
            if self.eof && s.len() < OBJECT_BASE_BYTES && s.iter().all(|&b| b == 0) {
                return Step::End;
            }
            let resume = find_signature(s).map_or(s.len().saturating_sub(3), |k| k);
            let resume = if self.eof && find_signature(s).is_none() { s.len() } else { resume };
            return Step::Bad(
                format!("{:02X?} where an object ('LOBJ') should start", &s[..s.len().min(4)]),
                resume,
                false,
            );
        };
        if s.len() < k + OBJECT_BASE_BYTES {
            return if self.eof {
                Step::Bad("the file ends inside an object header".into(), s.len(), false)
            } else {
                Step::NeedMore
            };
        }
        let o = &s[k..];
        let (header_bytes, version, size, kind) =
            (u16_at(o, 4) as usize, u16_at(o, 6), u32_at(o, 8) as usize, u32_at(o, 12));
        if size > MAX_OBJECT_BYTES || size < header_bytes || header_bytes < OBJECT_BASE_BYTES {
            return Step::Bad(
                format!("object of type {kind} with header {header_bytes} and size {size} bytes"),
                k + 4,
                false,
            );
        }
        if o.len() < size {
            return if self.eof {
                Step::Bad(format!("the file ends inside an object of {size} bytes"), s.len(), false)
            } else {
                Step::NeedMore
            };
        }
        let o = &o[..size];
        let next = k + size;
        if kind == object::LOG_CONTAINER {
            return Step::Bad("a log container inside a container".into(), next, true);
        }
        if !matches!(
            kind,
            object::CAN_MESSAGE
                | object::CAN_MESSAGE2
                | object::CAN_ERROR
                | object::CAN_ERROR_EXT
                | object::CAN_FD_MESSAGE
                | object::CAN_FD_MESSAGE_64
        ) {
            *self.other.entry(kind).or_default() += 1;
            self.objects += 1;
            self.pos += next;
            return Step::Other;
        }
        if !(1..=2).contains(&version) || header_bytes < OBJECT_HEADER_V1_BYTES {
            return Step::Bad(format!("object header version {version} of {header_bytes} bytes"), next, true);
        }
        let flags = u32_at(o, 16);
        let ticks = u64_at(o, 24);
        let (ns, digits) =
            if flags == TIME_TEN_MICS { (u128::from(ticks) * 10_000, 6) } else { (u128::from(ticks), 9) };
        let start = self.header.as_ref().map_or(0, |h| h.start_ns);
        let at = u64::try_from(start + ns).unwrap_or(u64::MAX);
        let frame = frame_of(kind, &o[header_bytes..], o, header_bytes);
        match frame {
            Ok((channel, frame, direction)) => {
                self.objects += 1;
                self.pos += next;
                let interface = self.interfaces.entry(channel).or_insert_with(|| format!("can{}", channel - 1)).clone();
                let timestamp = Timestamp::from_nanos(at, digits);
                Step::Frame(Record { timestamp, interface, frame, direction: Some(direction) })
            }
            Err(reason) => Step::Bad(reason, next, true),
        }
    }
}

fn id_of(raw: u32) -> Result<CanId, String> {
    let v = raw & !BLF_EXT_ID;
    if raw & BLF_EXT_ID != 0 {
        if v > crate::candump::CAN_EFF_MASK {
            return Err(format!("extended id 0x{v:X} has more than 29 bits"));
        }
        Ok(CanId::Extended(v))
    } else if v > CAN_SFF_MASK {
        Err(format!("standard id 0x{v:X} has more than 11 bits (and no extended flag)"))
    } else {
        Ok(CanId::Standard(v as u16))
    }
}

fn channel_of(c: u16) -> Result<u16, String> {
    if c == 0 {
        Err("channel 0 (BLF channels count from 1)".into())
    } else {
        Ok(c)
    }
}

/// A classic frame of raw DLC `dlc` (0–15) with the data bytes `data`.
fn classic(id: CanId, rtr: bool, dlc: u8, data: &[u8]) -> Result<LogFrame, String> {
    if dlc > 15 {
        return Err(format!("classic DLC {dlc} is over 15"));
    }
    let len = usize::from(dlc.min(8));
    let len8_dlc = (dlc > 8).then_some(dlc);
    Ok(if rtr {
        LogFrame::Remote { id, len: dlc.min(8), len8_dlc }
    } else {
        let mut d = data.get(..len).unwrap_or(data).to_vec();
        d.resize(len, 0);
        LogFrame::Data { id, data: d, len8_dlc }
    })
}

fn fd(id: CanId, brs: bool, esi: bool, len: usize, data: &[u8]) -> Result<LogFrame, String> {
    if !FD_LENGTHS.contains(&len) {
        return Err(format!("{len} valid bytes is no CAN FD length"));
    }
    let mut d = data.get(..len).unwrap_or(data).to_vec();
    d.resize(len, 0);
    let flags = FD_FLAG_FDF | if brs { FD_FLAG_BRS } else { 0 } | if esi { FD_FLAG_ESI } else { 0 };
    Ok(LogFrame::Fd { id, flags, data: d })
}

/// The channel, frame and direction of a frame object's payload `p`.
fn frame_of(kind: u32, p: &[u8], whole: &[u8], header_bytes: usize) -> Result<(u16, LogFrame, Direction), String> {
    let len = p.len();
    let need = |n: usize| {
        if len < n {
            Err(format!("object of type {kind} has {len} payload bytes, {n} needed"))
        } else {
            Ok(())
        }
    };
    let dir = |tx: bool| if tx { Direction::Tx } else { Direction::Rx };
    let error = || LogFrame::Error { class: 0, data: Vec::new() };
    match kind {
        object::CAN_MESSAGE | object::CAN_MESSAGE2 => {
            need(16)?;
            let flags = p[2];
            let frame = classic(id_of(u32_at(p, 4))?, flags & MSG_FLAG_RTR != 0, p[3], &p[8..16])?;
            Ok((channel_of(u16_at(p, 0))?, frame, dir(flags & MSG_FLAG_TX != 0)))
        }
        object::CAN_ERROR => {
            need(4)?;
            Ok((channel_of(u16_at(p, 0))?, error(), Direction::Rx))
        }
        object::CAN_ERROR_EXT => {
            need(32)?;
            Ok((channel_of(u16_at(p, 0))?, error(), Direction::Rx))
        }
        object::CAN_FD_MESSAGE => {
            need(84)?;
            let (flags, fd_flags) = (p[2], p[13]);
            let id = id_of(u32_at(p, 4))?;
            let frame = if fd_flags & FD_MSG_EDL != 0 {
                fd(id, fd_flags & FD_MSG_BRS != 0, fd_flags & FD_MSG_ESI != 0, usize::from(p[14]), &p[20..84])?
            } else {
                classic(id, flags & MSG_FLAG_RTR != 0, p[3], &p[20..28])?
            };
            Ok((channel_of(u16_at(p, 0))?, frame, dir(flags & MSG_FLAG_TX != 0)))
        }
        _ => {
            need(40)?;
            let (dlc, valid) = (p[1], usize::from(p[2]));
            let id = id_of(u32_at(p, 4))?;
            let flags = u32_at(p, 12);
            // The data ends at the extended data's offset where there is one
            // (from the object's start); bytes the object lacks are zero, as
            // CANoe and python-can read them.
            let end = match p[35] {
                0 => whole.len(),
                off => usize::from(off).min(whole.len()),
            };
            let data = whole.get(header_bytes + 40..end.max(header_bytes + 40)).unwrap_or_default();
            let frame = if flags & FD64_EDL != 0 {
                fd(id, flags & FD64_BRS != 0, flags & FD64_ESI != 0, valid, data)?
            } else {
                classic(id, flags & FD64_RTR != 0, dlc, data)?
            };
            Ok((channel_of(u16::from(p[0]))?, frame, dir(p[34] != 0)))
        }
    }
}

impl<R: Read> Iterator for BlfReader<R> {
    type Item = Result<(usize, Record), LogError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        if self.header.is_none() {
            match self.read_header() {
                Ok(h) => self.header = Some(h),
                Err(e) => {
                    self.done = true;
                    return Some(Err(e));
                }
            }
        }
        loop {
            match self.step() {
                Step::Frame(r) => return Some(Ok((self.objects, r))),
                Step::Other => {}
                Step::End => {
                    self.done = true;
                    return None;
                }
                Step::NeedMore => match self.fill() {
                    Ok(true) => {}
                    Ok(false) => self.eof = true,
                    Err(LogError::Object(o)) if self.on_error == OnError::Skip => {
                        self.skip(o);
                        if self.lost && !self.resync() {
                            self.eof = true;
                        }
                    }
                    Err(e) => {
                        self.done = true;
                        return Some(Err(e));
                    }
                },
                Step::Bad(reason, resume, object) => {
                    let e = self.error(reason);
                    self.objects += usize::from(object);
                    match self.on_error {
                        OnError::Fail => {
                            self.done = true;
                            return Some(Err(LogError::Object(e)));
                        }
                        OnError::Skip => {
                            self.skip(e);
                            self.pos = (self.pos + resume.max(1)).min(self.stream.len());
                        }
                    }
                }
            }
        }
    }
}

impl<R: Read> BlfReader<R> {
    fn skip(&mut self, e: ObjectError) {
        self.skipped_count += 1;
        if self.skipped.len() < MAX_KEPT {
            self.skipped.push(e);
        }
    }

    /// After a top-level object whose size cannot be trusted: reads on to
    /// the next `LOBJ` at the file's level, 4 KiB at a time ([`RESYNC_BYTES`]),
    /// handing what follows it back to the next read. `false` at the end of
    /// the file.
    fn resync(&mut self) -> bool {
        self.lost = false;
        let mut buf = vec![0_u8; RESYNC_BYTES];
        // The last 3 bytes of a chunk are kept: a signature may straddle.
        let mut kept = 0;
        loop {
            let n = match self.read_full(&mut buf[kept..]) {
                Ok(n) => n,
                Err(_) => return false,
            };
            let have = kept + n;
            if let Some(k) = find_signature(&buf[..have]) {
                self.carry.splice(0..0, buf[k..have].iter().copied());
                self.file_pos -= (have - k) as u64;
                return true;
            }
            if n == 0 {
                return false;
            }
            kept = have.min(3);
            buf.copy_within(have - kept..have, 0);
        }
    }
}

#[cfg(test)]
mod tests;
