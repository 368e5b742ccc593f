//! A SocketCAN port (the `socketcan` crate): classic and CAN FD frames, the
//! kernel's receive timestamps, error frames, and conversions between
//! SocketCAN frames, [`RawFrame`] (shared memory) and [`LogFrame`] (candump).

use crate::shm::{raw_flags, RawFrame};
use can_log::candump::{CanId, LogFrame, Record, Timestamp, CAN_EFF_FLAG, CAN_EFF_MASK, CAN_ERR_FLAG, CAN_SFF_MASK};
use embedded_can::Frame as _;
use socketcan::frame::{can_frame_default, canfd_frame_default};
use socketcan::{CanAnyFrame, CanFdSocket, Frame as _, Socket, SocketOptions};
use std::io;
use std::os::fd::{AsRawFd, RawFd};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

/// `CAN_RTR_FLAG`: remote transmission request.
pub const CAN_RTR_FLAG: u32 = 0x4000_0000;

/// Frames one [`CanPort::recv_batch`] takes from the socket with one
/// `recvmmsg(2)`.
pub const RX_BATCH: usize = 64;

/// `CANFD_MTU`: the bytes of a `struct canfd_frame`.
const CANFD_MTU: usize = 72;
/// `CAN_MTU`: the bytes of a classic `struct can_frame`.
const CAN_MTU: usize = 16;
/// Control-message space per frame: one `SCM_TIMESTAMPNS` (a 16-byte
/// header and a 16-byte `timespec` on 64-bit Linux), with room to spare.
const CTRL_BYTES: usize = 64;

/// The buffers of one `recvmmsg` (allocated once per port).
struct RxBuffers {
    frames: Box<[[u8; CANFD_MTU]; RX_BATCH]>,
    ctrl: Box<[[u64; CTRL_BYTES / 8]; RX_BATCH]>,
}

impl std::fmt::Debug for RxBuffers {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RxBuffers").field("frames", &RX_BATCH).finish()
    }
}

/// An open CAN interface.
#[derive(Debug)]
pub struct CanPort {
    name: String,
    sock: CanFdSocket,
    rx: RxBuffers,
}

impl CanPort {
    /// Opens `ifname` for classic and CAN FD frames, non-blocking, with
    /// kernel receive timestamps and every error class delivered as error
    /// frames.
    ///
    /// # Errors
    /// The interface does not exist or the socket cannot be configured.
    pub fn open(ifname: &str) -> io::Result<Self> {
        let sock = CanFdSocket::open(ifname).map_err(|e| match crate::link::never_opens(ifname) {
            Some(why) => io::Error::new(io::ErrorKind::Unsupported, why),
            None => io::Error::new(e.kind(), format!("opening CAN interface {ifname}: {e}")),
        })?;
        sock.set_nonblocking(true)?;
        sock.set_recv_timestamp(true)?;
        sock.set_error_filter_accept_all()?;
        let rx =
            RxBuffers { frames: Box::new([[0; CANFD_MTU]; RX_BATCH]), ctrl: Box::new([[0; CTRL_BYTES / 8]; RX_BATCH]) };
        Ok(Self { name: ifname.to_owned(), sock, rx })
    }

    /// The interface name.
    #[must_use]
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Also receive the frames this socket sends (with [`raw_flags::TX`]
    /// unknown: the kernel marks them only in `recvmsg` flags).
    ///
    /// # Errors
    /// setsockopt failed.
    pub fn set_recv_own(&self, on: bool) -> io::Result<()> {
        self.sock.set_recv_own_msgs(on)
    }

    /// Accepts only these ids (exact 11- or 29-bit matches) plus error
    /// frames; an empty list accepts everything.
    ///
    /// # Errors
    /// setsockopt failed.
    pub fn set_id_filter(&self, ids: &[u32]) -> io::Result<()> {
        if ids.is_empty() {
            return self.sock.set_filter_accept_all();
        }
        let filters: Vec<socketcan::CanFilter> = ids
            .iter()
            .map(|&id| {
                if id & CAN_EFF_FLAG != 0 {
                    socketcan::CanFilter::new(id, CAN_EFF_FLAG | CAN_RTR_FLAG | CAN_EFF_MASK)
                } else {
                    socketcan::CanFilter::new(id, CAN_EFF_FLAG | CAN_RTR_FLAG | CAN_SFF_MASK)
                }
            })
            .collect();
        self.sock.set_filters(&filters)
    }

    /// The next received frame, or `None` when none is waiting.
    ///
    /// # Errors
    /// The socket failed (`ENETDOWN` while the interface is down).
    pub fn recv(&self) -> io::Result<Option<RawFrame>> {
        match self.sock.read_frame_with_timestamp() {
            Ok((frame, ts)) => {
                let mut raw = from_socketcan(&frame);
                raw.time_ns = system_ns(ts);
                Ok(Some(raw))
            }
            Err(e) if e.kind() == io::ErrorKind::WouldBlock => Ok(None),
            Err(e) => Err(e),
        }
    }

    /// Appends the frames waiting in the socket, up to [`RX_BATCH`], to
    /// `out` with one `recvmmsg(2)` (what `recv` does for one frame, without
    /// a system call per frame); returns how many. Each frame carries its
    /// kernel receive timestamp.
    ///
    /// # Errors
    /// The socket failed (`ENETDOWN` while the interface is down).
    pub fn recv_batch(&mut self, out: &mut Vec<RawFrame>) -> io::Result<usize> {
        // SAFETY: all-zero is a valid value of these plain C structs.
        let mut iov: [libc::iovec; RX_BATCH] = unsafe { std::mem::zeroed() };
        // SAFETY: as above.
        let mut hdrs: [libc::mmsghdr; RX_BATCH] = unsafe { std::mem::zeroed() };
        for (((h, v), f), c) in
            hdrs.iter_mut().zip(iov.iter_mut()).zip(self.rx.frames.iter_mut()).zip(self.rx.ctrl.iter_mut())
        {
            v.iov_base = f.as_mut_ptr().cast();
            v.iov_len = CANFD_MTU;
            h.msg_hdr.msg_iov = std::ptr::from_mut(v);
            h.msg_hdr.msg_iovlen = 1;
            h.msg_hdr.msg_control = c.as_mut_ptr().cast();
            h.msg_hdr.msg_controllen = CTRL_BYTES as _;
        }
        // SAFETY: RX_BATCH headers, each pointing at one iovec over a
        // CANFD_MTU buffer and at CTRL_BYTES of 8-aligned control space, all
        // alive for the call; non-blocking, no timeout.
        let n = unsafe {
            libc::recvmmsg(
                self.sock.as_raw_fd(),
                hdrs.as_mut_ptr(),
                RX_BATCH as _,
                libc::MSG_DONTWAIT as _,
                std::ptr::null_mut(),
            )
        };
        if n < 0 {
            let e = io::Error::last_os_error();
            return match e.kind() {
                io::ErrorKind::WouldBlock | io::ErrorKind::Interrupted => Ok(0),
                _ => Err(e),
            };
        }
        let n = usize::try_from(n).unwrap_or(0).min(RX_BATCH);
        for (h, f) in hdrs.iter().zip(self.rx.frames.iter()).take(n) {
            let mut raw = frame_from_bytes(f, h.msg_len as usize);
            raw.time_ns = timestamp_ns(&h.msg_hdr).unwrap_or_else(now_ns);
            out.push(raw);
        }
        Ok(n)
    }

    /// Sets the socket's receive queue to `bytes` (`SO_RCVBUFFORCE`, which
    /// needs `CAP_NET_ADMIN`, else `SO_RCVBUF`, capped by
    /// `net.core.rmem_max`); returns the size the kernel reports (twice the
    /// request, for its bookkeeping). 0 leaves the default.
    ///
    /// # Errors
    /// setsockopt failed.
    pub fn set_rx_buffer(&self, bytes: u32) -> io::Result<u32> {
        let fd = self.sock.as_raw_fd();
        if bytes > 0 {
            let v = libc::c_int::try_from(bytes).unwrap_or(libc::c_int::MAX);
            let len = std::mem::size_of::<libc::c_int>() as libc::socklen_t;
            // SAFETY: a valid socket and a c_int option value of `len` bytes.
            let forced =
                unsafe { libc::setsockopt(fd, libc::SOL_SOCKET, libc::SO_RCVBUFFORCE, (&raw const v).cast(), len) };
            // SAFETY: as above.
            if forced != 0
                && unsafe { libc::setsockopt(fd, libc::SOL_SOCKET, libc::SO_RCVBUF, (&raw const v).cast(), len) } != 0
            {
                return Err(io::Error::last_os_error());
            }
        }
        let mut got: libc::c_int = 0;
        let mut len = std::mem::size_of::<libc::c_int>() as libc::socklen_t;
        // SAFETY: a valid socket, a c_int out-value and its length.
        if unsafe { libc::getsockopt(fd, libc::SOL_SOCKET, libc::SO_RCVBUF, (&raw mut got).cast(), &raw mut len) } != 0
        {
            return Err(io::Error::last_os_error());
        }
        Ok(u32::try_from(got).unwrap_or(0))
    }

    /// Waits up to `timeout` for the socket to become readable.
    ///
    /// # Errors
    /// poll failed.
    pub fn wait_readable(&self, timeout: Duration) -> io::Result<bool> {
        wait_readable(self.as_raw_fd(), timeout)
    }

    /// Sends a frame; `ENOBUFS` (a full transmit queue) is retried for up to
    /// 50 ms.
    ///
    /// # Errors
    /// The frame is malformed or the interface refused it.
    pub fn send(&self, raw: &RawFrame) -> io::Result<()> {
        let frame = to_socketcan(raw)?;
        let deadline = std::time::Instant::now() + Duration::from_millis(50);
        loop {
            match self.sock.write_frame(&frame) {
                Ok(()) => return Ok(()),
                Err(e)
                    if (e.raw_os_error() == Some(libc::ENOBUFS) || e.kind() == io::ErrorKind::WouldBlock)
                        && std::time::Instant::now() < deadline =>
                {
                    std::thread::sleep(Duration::from_micros(200));
                }
                Err(e) => return Err(e),
            }
        }
    }
}

impl AsRawFd for CanPort {
    fn as_raw_fd(&self) -> RawFd {
        self.sock.as_raw_fd()
    }
}

/// Nanoseconds since the epoch.
#[must_use]
pub fn system_ns(t: SystemTime) -> u64 {
    t.duration_since(UNIX_EPOCH).map_or(0, |d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
}

/// Now, ns since the epoch.
#[must_use]
pub fn now_ns() -> u64 {
    system_ns(SystemTime::now())
}

/// The `SCM_TIMESTAMPNS` of a received message, ns since the epoch.
fn timestamp_ns(msg: &libc::msghdr) -> Option<u64> {
    // SAFETY: `msg` was filled by recvmmsg: its control pointer and length
    // describe the control messages the kernel wrote (CMSG_* walk them
    // within msg_controllen).
    unsafe {
        let mut c = libc::CMSG_FIRSTHDR(msg);
        while !c.is_null() {
            if (*c).cmsg_level == libc::SOL_SOCKET && (*c).cmsg_type == libc::SCM_TIMESTAMPNS {
                let ts: libc::timespec = std::ptr::read_unaligned(libc::CMSG_DATA(c).cast());
                let secs = u64::try_from(ts.tv_sec).ok()?;
                let nanos = u64::try_from(ts.tv_nsec).ok()?;
                return Some(secs.saturating_mul(1_000_000_000).saturating_add(nanos));
            }
            c = libc::CMSG_NXTHDR(msg, c);
        }
    }
    None
}

/// A frame from the bytes `read` returns on a CAN FD socket: a 16-byte
/// `struct can_frame` (`CAN_MTU`) or a 72-byte `struct canfd_frame`
/// (`CANFD_MTU`), as [`from_socketcan`] converts the crate's frames.
fn frame_from_bytes(b: &[u8; CANFD_MTU], len: usize) -> RawFrame {
    let can_id = u32::from_ne_bytes([b[0], b[1], b[2], b[3]]);
    let mut raw = RawFrame { can_id, ..RawFrame::default() };
    if len >= CANFD_MTU {
        let n = usize::from(b[4]).min(64);
        raw.len = n as u8;
        raw.data[..n].copy_from_slice(&b[8..8 + n]);
        raw.flags = raw_flags::FDF | (b[5] & (raw_flags::BRS | raw_flags::ESI));
    } else if len >= CAN_MTU {
        let dlc = usize::from(b[4]).min(8);
        raw.len = dlc as u8;
        if can_id & CAN_RTR_FLAG == 0 || can_id & CAN_ERR_FLAG != 0 {
            raw.data[..dlc].copy_from_slice(&b[8..8 + dlc]);
        }
        if can_id & (CAN_RTR_FLAG | CAN_ERR_FLAG) == 0 && dlc == 8 && (9..=15).contains(&b[7]) {
            raw.len8_dlc = b[7];
        }
    }
    raw
}

fn from_socketcan(frame: &CanAnyFrame) -> RawFrame {
    let mut raw = RawFrame { can_id: frame.id_word(), ..RawFrame::default() };
    match frame {
        CanAnyFrame::Normal(f) => {
            let d = f.data();
            raw.len = d.len() as u8;
            raw.data[..d.len()].copy_from_slice(d);
            let cf: &libc::can_frame = f.as_ref();
            if d.len() == 8 && (9..=15).contains(&cf.len8_dlc) {
                raw.len8_dlc = cf.len8_dlc;
            }
        }
        CanAnyFrame::Remote(f) => {
            raw.len = f.dlc() as u8;
        }
        CanAnyFrame::Error(f) => {
            let d = f.data();
            raw.len = d.len() as u8;
            raw.data[..d.len()].copy_from_slice(d);
        }
        CanAnyFrame::Fd(f) => {
            let d = f.data();
            raw.len = d.len() as u8;
            raw.data[..d.len()].copy_from_slice(d);
            raw.flags = raw_flags::FDF
                | if f.is_brs() { raw_flags::BRS } else { 0 }
                | if f.is_esi() { raw_flags::ESI } else { 0 };
        }
    }
    raw
}

fn to_socketcan(raw: &RawFrame) -> io::Result<CanAnyFrame> {
    let len = usize::from(raw.len);
    let bad = |m: &str| io::Error::new(io::ErrorKind::InvalidInput, format!("frame 0x{:X}: {m}", raw.can_id));
    if raw.flags & raw_flags::FDF != 0 {
        if len > 64 || can_log::candump::FD_LENGTHS.binary_search(&len).is_err() {
            return Err(bad("not a CAN FD length"));
        }
        let mut f = canfd_frame_default();
        f.can_id = raw.can_id;
        f.len = raw.len;
        f.flags = raw.flags & (raw_flags::BRS | raw_flags::ESI);
        f.data[..len].copy_from_slice(&raw.data[..len]);
        Ok(CanAnyFrame::from(f))
    } else {
        if len > 8 {
            return Err(bad("a classic frame carries at most 8 bytes"));
        }
        let mut f = can_frame_default();
        f.can_id = raw.can_id;
        f.can_dlc = raw.len;
        if len == 8 && (9..=15).contains(&raw.len8_dlc) {
            f.len8_dlc = raw.len8_dlc;
        }
        if raw.can_id & CAN_RTR_FLAG == 0 {
            f.data[..len].copy_from_slice(&raw.data[..len]);
        }
        Ok(CanAnyFrame::from(f))
    }
}

const HEX: &[u8; 16] = b"0123456789ABCDEF";

fn push_hex_digits(buf: &mut Vec<u8>, v: u32, digits: u32) {
    for k in (0..digits).rev() {
        buf.push(HEX[((v >> (4 * k)) & 0xF) as usize]);
    }
}

fn push_decimal(buf: &mut Vec<u8>, mut v: u64, min_digits: usize) {
    let mut tmp = [0_u8; 20];
    let mut n = 0;
    while v > 0 || n < min_digits {
        tmp[n] = b'0' + (v % 10) as u8;
        v /= 10;
        n += 1;
    }
    buf.extend(tmp[..n].iter().rev());
}

/// Appends the `candump -L` line of a received frame and a newline to
/// `buf`, without allocating: byte for byte `format_record(&record(interface,
/// raw))` (the test compares them), at the cost of a few instructions per
/// byte, which is what lets the bridge log a saturated bus in a slow VM.
pub fn append_log_line(buf: &mut Vec<u8>, interface: &str, raw: &RawFrame) {
    buf.push(b'(');
    push_decimal(buf, raw.time_ns / 1_000_000_000, 1);
    buf.push(b'.');
    push_decimal(buf, raw.time_ns % 1_000_000_000 / 1000, 6);
    buf.extend_from_slice(b") ");
    buf.extend_from_slice(interface.as_bytes());
    buf.push(b' ');
    let len = usize::from(raw.len).min(64);
    let id = |buf: &mut Vec<u8>| {
        if raw.can_id & CAN_EFF_FLAG != 0 {
            push_hex_digits(buf, raw.can_id & CAN_EFF_MASK, 8);
        } else {
            push_hex_digits(buf, raw.can_id & CAN_SFF_MASK, 3);
        }
        buf.push(b'#');
    };
    let data = |buf: &mut Vec<u8>, n: usize| {
        for &b in &raw.data[..n] {
            buf.push(HEX[usize::from(b >> 4)]);
            buf.push(HEX[usize::from(b & 0xF)]);
        }
    };
    let len8 = |buf: &mut Vec<u8>| {
        if raw.len8_dlc >= 9 {
            buf.push(b'_');
            push_hex_digits(buf, u32::from(raw.len8_dlc), if raw.len8_dlc > 15 { 2 } else { 1 });
        }
    };
    if raw.can_id & CAN_ERR_FLAG != 0 {
        push_hex_digits(buf, (raw.can_id & CAN_EFF_MASK) | CAN_ERR_FLAG, 8);
        buf.push(b'#');
        data(buf, len.min(8));
    } else if raw.flags & raw_flags::FDF != 0 {
        id(buf);
        buf.push(b'#');
        let flags = raw.flags & (raw_flags::BRS | raw_flags::ESI | raw_flags::FDF);
        push_hex_digits(buf, u32::from(flags), if flags > 15 { 2 } else { 1 });
        data(buf, len);
    } else if raw.can_id & CAN_RTR_FLAG != 0 {
        id(buf);
        buf.push(b'R');
        let n = raw.len.min(8);
        if n > 0 {
            push_decimal(buf, u64::from(n), 1);
        }
        len8(buf);
    } else {
        id(buf);
        data(buf, len.min(8));
        len8(buf);
    }
    buf.push(b'\n');
}

/// The candump form of a frame.
#[must_use]
pub fn to_log_frame(raw: &RawFrame) -> LogFrame {
    let len = usize::from(raw.len).min(64);
    let id = if raw.can_id & CAN_EFF_FLAG != 0 {
        CanId::Extended(raw.can_id & CAN_EFF_MASK)
    } else {
        CanId::Standard((raw.can_id & CAN_SFF_MASK) as u16)
    };
    let len8 = (raw.len8_dlc >= 9).then_some(raw.len8_dlc);
    if raw.can_id & CAN_ERR_FLAG != 0 {
        LogFrame::Error { class: raw.can_id & CAN_EFF_MASK, data: raw.data[..len.min(8)].to_vec() }
    } else if raw.flags & raw_flags::FDF != 0 {
        // The flags as the kernel reports them: FDF (0x04) is set on every
        // CAN FD frame, as `candump -L` prints it.
        LogFrame::Fd {
            id,
            flags: raw.flags & (raw_flags::BRS | raw_flags::ESI | raw_flags::FDF),
            data: raw.data[..len].to_vec(),
        }
    } else if raw.can_id & CAN_RTR_FLAG != 0 {
        LogFrame::Remote { id, len: raw.len.min(8), len8_dlc: len8 }
    } else {
        LogFrame::Data { id, data: raw.data[..len.min(8)].to_vec(), len8_dlc: len8 }
    }
}

/// A candump frame as a [`RawFrame`] (time 0); `None` for a CAN XL frame,
/// which a classic or FD socket cannot carry.
#[must_use]
pub fn from_log_frame(f: &LogFrame) -> Option<RawFrame> {
    let mut raw = RawFrame::default();
    let id_word = |id: &CanId| match id {
        CanId::Standard(v) => u32::from(*v),
        CanId::Extended(v) => *v | CAN_EFF_FLAG,
    };
    let put = |raw: &mut RawFrame, d: &[u8]| {
        let n = d.len().min(64);
        raw.data[..n].copy_from_slice(&d[..n]);
        raw.len = n as u8;
    };
    match f {
        LogFrame::Data { id, data, len8_dlc } => {
            raw.can_id = id_word(id);
            put(&mut raw, data);
            raw.len8_dlc = len8_dlc.unwrap_or(0);
        }
        LogFrame::Remote { id, len, len8_dlc } => {
            raw.can_id = id_word(id) | CAN_RTR_FLAG;
            raw.len = *len;
            raw.len8_dlc = len8_dlc.unwrap_or(0);
        }
        LogFrame::Fd { id, flags, data } => {
            raw.can_id = id_word(id);
            put(&mut raw, data);
            raw.flags = raw_flags::FDF | (flags & (raw_flags::BRS | raw_flags::ESI));
        }
        LogFrame::Error { class, data } => {
            raw.can_id = (class & CAN_EFF_MASK) | CAN_ERR_FLAG;
            put(&mut raw, data);
        }
        LogFrame::Xl(_) => return None,
    }
    Some(raw)
}

/// A log record of a frame seen on `interface` at `time_ns`.
#[must_use]
pub fn record(interface: &str, raw: &RawFrame) -> Record {
    Record {
        timestamp: Timestamp::from_nanos(raw.time_ns, 6),
        interface: interface.to_owned(),
        frame: to_log_frame(raw),
        direction: None,
    }
}

/// The payload of a frame (its first `len` bytes).
#[must_use]
pub fn payload(raw: &RawFrame) -> &[u8] {
    &raw.data[..usize::from(raw.len).min(64)]
}

/// The embedded-can id of a frame.
#[must_use]
pub fn id_of(raw: &RawFrame) -> embedded_can::Id {
    if raw.can_id & CAN_EFF_FLAG != 0 {
        embedded_can::ExtendedId::new(raw.can_id & CAN_EFF_MASK)
            .map_or(embedded_can::Id::Standard(embedded_can::StandardId::ZERO), embedded_can::Id::Extended)
    } else {
        embedded_can::StandardId::new((raw.can_id & CAN_SFF_MASK) as u16)
            .map_or(embedded_can::Id::Standard(embedded_can::StandardId::ZERO), embedded_can::Id::Standard)
    }
}

/// A [`RawFrame`] from a firmware-core classic or FD frame.
#[must_use]
pub fn raw_from_parts(id: embedded_can::Id, data: &[u8], fd: bool, brs: bool) -> RawFrame {
    let mut raw = RawFrame { can_id: firmware_core::wire::raw_id(id), ..RawFrame::default() };
    let n = data.len().min(64);
    raw.data[..n].copy_from_slice(&data[..n]);
    raw.len = n as u8;
    if fd {
        raw.flags = raw_flags::FDF | if brs { raw_flags::BRS } else { 0 };
    }
    raw
}

/// Waits up to `timeout` for `fd` to become readable (`false`: it did not,
/// or a signal came first).
///
/// # Errors
/// poll failed.
pub fn wait_readable(fd: RawFd, timeout: Duration) -> io::Result<bool> {
    let mut pfd = libc::pollfd { fd, events: libc::POLLIN, revents: 0 };
    let ms = libc::c_int::try_from(timeout.as_millis()).unwrap_or(libc::c_int::MAX);
    // SAFETY: one valid pollfd for the duration of the call.
    let n = unsafe { libc::poll(&raw mut pfd, 1, ms) };
    if n < 0 {
        let e = io::Error::last_os_error();
        if e.kind() == io::ErrorKind::Interrupted {
            return Ok(false);
        }
        return Err(e);
    }
    Ok(n > 0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn log_and_raw_forms_are_inverse() {
        let frames = [
            LogFrame::Data { id: CanId::Standard(0x123), data: vec![1, 2, 3], len8_dlc: None },
            LogFrame::Data { id: CanId::Extended(0x1234_5678), data: vec![0; 8], len8_dlc: Some(12) },
            LogFrame::Remote { id: CanId::Standard(0x7FF), len: 5, len8_dlc: None },
            LogFrame::Fd { id: CanId::Standard(0x3A0), flags: 5, data: vec![0xAA; 64] },
            LogFrame::Fd { id: CanId::Extended(0x1), flags: 7, data: vec![] },
            LogFrame::Error { class: 0x40, data: vec![0, 0, 0, 0, 0, 0, 0, 0] },
        ];
        for f in frames {
            assert_eq!(to_log_frame(&from_log_frame(&f).expect("a classic or FD frame")), f);
        }
        let xl = can_log::candump::XlFrame { prio: 0x123, vcid: 0x45, flags: 0x81, sdt: 0, af: 0, data: vec![1] };
        assert_eq!(from_log_frame(&LogFrame::Xl(xl)), None, "no classic or FD socket carries CAN XL");
    }

    #[test]
    fn raw_frames_convert_to_socketcan_frames_and_back() {
        let frames = [
            LogFrame::Data { id: CanId::Standard(0x0C1), data: vec![9, 8, 7, 6, 5, 4, 3, 2], len8_dlc: None },
            LogFrame::Fd { id: CanId::Standard(0x3A0), flags: 5, data: vec![0x55; 64] },
            LogFrame::Remote { id: CanId::Extended(0x1ABC), len: 3, len8_dlc: None },
        ];
        for f in frames {
            let raw = from_log_frame(&f).expect("a classic or FD frame");
            let sc = to_socketcan(&raw).expect("valid frame");
            assert_eq!(to_log_frame(&from_socketcan(&sc)), f);
        }
        let bad = RawFrame { can_id: 0x10, len: 9, ..RawFrame::default() };
        assert!(to_socketcan(&bad).is_err());
    }

    /// The allocation-free log line is `format_record` of `record`, byte for
    /// byte, for every kind of frame, length, flag and timestamp.
    #[test]
    fn fast_log_lines_equal_the_formatter() {
        let mut r = 0x9E37_79B9_7F4A_7C15_u64;
        let mut next = move || {
            r ^= r << 13;
            r ^= r >> 7;
            r ^= r << 17;
            r
        };
        let mut buf = Vec::new();
        for i in 0..20_000 {
            let v = next();
            let kind = i % 5;
            let mut raw = RawFrame {
                time_ns: if i % 7 == 0 { v % 1_000_000_000 } else { v >> 4 },
                can_id: (v >> 32) as u32 & CAN_EFF_MASK,
                ..RawFrame::default()
            };
            if v & 1 == 0 {
                raw.can_id &= CAN_SFF_MASK;
            } else {
                raw.can_id |= CAN_EFF_FLAG;
            }
            for d in &mut raw.data {
                *d = next() as u8;
            }
            match kind {
                0 => raw.len = (v >> 8) as u8 % 9,
                1 => {
                    raw.len = 8;
                    raw.len8_dlc = 9 + (v >> 9) as u8 % 7;
                }
                2 => {
                    raw.can_id |= CAN_RTR_FLAG;
                    raw.len = (v >> 8) as u8 % 9;
                    raw.len8_dlc = if raw.len == 8 && v & 2 != 0 { 12 } else { 0 };
                }
                3 => {
                    raw.flags = raw_flags::FDF | ((v >> 10) as u8 & 3);
                    raw.len =
                        can_log::candump::FD_LENGTHS[(v >> 12) as usize % can_log::candump::FD_LENGTHS.len()] as u8;
                }
                _ => {
                    raw.can_id = CAN_ERR_FLAG | ((v >> 20) as u32 & 0x1FF);
                    raw.len = 8;
                }
            }
            // Payload bytes at and above len are 0 (RawFrame's invariant).
            let keep = if kind == 2 { 0 } else { usize::from(raw.len) };
            for d in &mut raw.data[keep..] {
                *d = 0;
            }
            buf.clear();
            append_log_line(&mut buf, "vcan0", &raw);
            let want = can_log::candump::format_record(&record("vcan0", &raw)) + "\n";
            assert_eq!(String::from_utf8(buf.clone()).unwrap(), want, "{raw:?}");
        }
    }

    /// The bytes of a frame as `read` on a CAN FD socket returns them.
    fn wire_bytes(f: &CanAnyFrame) -> ([u8; CANFD_MTU], usize) {
        let mut b = [0_u8; CANFD_MTU];
        let len = match f {
            CanAnyFrame::Fd(fd) => {
                let c: &libc::canfd_frame = fd.as_ref();
                b[..4].copy_from_slice(&c.can_id.to_ne_bytes());
                b[4] = c.len;
                b[5] = c.flags;
                b[8..].copy_from_slice(&c.data);
                CANFD_MTU
            }
            CanAnyFrame::Normal(x) => classic(&mut b, x.as_ref()),
            CanAnyFrame::Remote(x) => classic(&mut b, x.as_ref()),
            CanAnyFrame::Error(x) => classic(&mut b, x.as_ref()),
        };
        (b, len)
    }

    fn classic(b: &mut [u8; CANFD_MTU], c: &libc::can_frame) -> usize {
        b[..4].copy_from_slice(&c.can_id.to_ne_bytes());
        b[4] = c.can_dlc;
        b[7] = c.len8_dlc;
        b[8..16].copy_from_slice(&c.data);
        CAN_MTU
    }

    /// `recv_batch` decodes the kernel's bytes exactly as `recv` converts
    /// the socketcan crate's frames: every kind, id width, length, the raw
    /// DLC of a classic 8-byte frame, BRS/ESI.
    #[test]
    fn batched_and_single_reads_decode_frames_alike() {
        let mut frames = Vec::new();
        for len in 0..=8_u8 {
            let mut c = can_frame_default();
            c.can_id = 0x100 + u32::from(len);
            c.can_dlc = len;
            for (i, d) in c.data.iter_mut().enumerate().take(usize::from(len)) {
                *d = 0x10 * len + i as u8;
            }
            frames.push(CanAnyFrame::from(c));
        }
        let mut c = can_frame_default();
        c.can_id = 0x1ABC_DEF0 | CAN_EFF_FLAG;
        c.can_dlc = 8;
        c.len8_dlc = 13;
        c.data = [1, 2, 3, 4, 5, 6, 7, 8];
        frames.push(CanAnyFrame::from(c));
        let mut c = can_frame_default();
        c.can_id = 0x7FF | CAN_RTR_FLAG;
        c.can_dlc = 5;
        frames.push(CanAnyFrame::from(c));
        let mut c = can_frame_default();
        c.can_id = CAN_ERR_FLAG | 0x40;
        c.can_dlc = 8;
        c.data = [0, 4, 0, 0, 0, 0, 9, 1];
        frames.push(CanAnyFrame::from(c));
        for (len, flags) in [(0_u8, 0_u8), (12, 1), (64, 3), (20, 2), (8, 0)] {
            let mut f = canfd_frame_default();
            f.can_id = 0x3A0 | if flags == 3 { CAN_EFF_FLAG } else { 0 };
            f.len = len;
            f.flags = flags;
            for (i, d) in f.data.iter_mut().enumerate().take(usize::from(len)) {
                *d = i as u8 ^ 0x5A;
            }
            frames.push(CanAnyFrame::from(f));
        }
        for f in &frames {
            let (b, len) = wire_bytes(f);
            assert_eq!(frame_from_bytes(&b, len), from_socketcan(f), "{f:?}");
        }
    }
}
