//! A SocketCAN port (the `socketcan` crate): classic and CAN FD frames, the
//! kernel's receive timestamps, error frames, and conversions between
//! SocketCAN frames, [`RawFrame`] (shared memory) and [`LogFrame`] (candump).

use crate::candump::{CanId, LogFrame, Record, Timestamp, CAN_EFF_FLAG, CAN_EFF_MASK, CAN_ERR_FLAG, CAN_SFF_MASK};
use crate::shm::{raw_flags, RawFrame};
use embedded_can::Frame as _;
use socketcan::frame::{can_frame_default, canfd_frame_default};
use socketcan::{CanAnyFrame, CanFdSocket, CanInterface, Frame as _, Socket, SocketOptions};
use std::io;
use std::os::fd::{AsRawFd, RawFd};
use std::time::{Duration, SystemTime, UNIX_EPOCH};

/// `CAN_RTR_FLAG`: remote transmission request.
pub const CAN_RTR_FLAG: u32 = 0x4000_0000;

/// An open CAN interface.
#[derive(Debug)]
pub struct CanPort {
    name: String,
    sock: CanFdSocket,
}

impl CanPort {
    /// Opens `ifname` for classic and CAN FD frames, non-blocking, with
    /// kernel receive timestamps and every error class delivered as error
    /// frames.
    ///
    /// # Errors
    /// The interface does not exist or the socket cannot be configured.
    pub fn open(ifname: &str) -> io::Result<Self> {
        let sock = CanFdSocket::open(ifname)
            .map_err(|e| io::Error::new(e.kind(), format!("opening CAN interface {ifname}: {e}")))?;
        sock.set_nonblocking(true)?;
        sock.set_recv_timestamp(true)?;
        sock.set_error_filter_accept_all()?;
        Ok(Self { name: ifname.to_owned(), sock })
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

    /// Waits up to `timeout` for the socket to become readable.
    ///
    /// # Errors
    /// poll failed.
    pub fn wait_readable(&self, timeout: Duration) -> io::Result<bool> {
        let mut pfd = libc::pollfd { fd: self.as_raw_fd(), events: libc::POLLIN, revents: 0 };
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

/// Creates a virtual CAN interface (`ip link add NAME type vcan`), sets the
/// CAN FD MTU when `fd` is true, and brings it up. Needs `CAP_NET_ADMIN`.
///
/// # Errors
/// Netlink refused (no vcan module, no permission).
pub fn create_vcan(name: &str, fd: bool) -> anyhow::Result<()> {
    let iface = match CanInterface::open(name) {
        Ok(i) => i,
        Err(_) => CanInterface::create_vcan(name, None).map_err(|e| anyhow::anyhow!("creating {name}: {e}"))?,
    };
    if fd {
        iface.set_mtu(socketcan::nl::Mtu::Fd).map_err(|e| anyhow::anyhow!("{name}: setting the CAN FD MTU: {e}"))?;
    }
    iface.bring_up().map_err(|e| anyhow::anyhow!("{name}: up: {e}"))
}

/// Brings an interface up or down (`ip link set NAME up|down`).
///
/// # Errors
/// Netlink refused.
pub fn set_link(name: &str, up: bool) -> anyhow::Result<()> {
    let iface = CanInterface::open(name).map_err(|e| anyhow::anyhow!("{name}: {e}"))?;
    if up { iface.bring_up() } else { iface.bring_down() }.map_err(|e| anyhow::anyhow!("{name}: {e}"))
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
        if len > 64 || crate::candump::FD_LENGTHS.binary_search(&len).is_err() {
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

/// A candump frame as a [`RawFrame`] (time 0).
#[must_use]
pub fn from_log_frame(f: &LogFrame) -> RawFrame {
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
    }
    raw
}

/// A log record of a frame seen on `interface` at `time_ns`.
#[must_use]
pub fn record(interface: &str, raw: &RawFrame) -> Record {
    Record {
        timestamp: Timestamp {
            secs: raw.time_ns / 1_000_000_000,
            nanos: (raw.time_ns % 1_000_000_000) as u32,
            digits: 6,
        },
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
            assert_eq!(to_log_frame(&from_log_frame(&f)), f);
        }
    }

    #[test]
    fn raw_frames_convert_to_socketcan_frames_and_back() {
        let frames = [
            LogFrame::Data { id: CanId::Standard(0x0C1), data: vec![9, 8, 7, 6, 5, 4, 3, 2], len8_dlc: None },
            LogFrame::Fd { id: CanId::Standard(0x3A0), flags: 5, data: vec![0x55; 64] },
            LogFrame::Remote { id: CanId::Extended(0x1ABC), len: 3, len8_dlc: None },
        ];
        for f in frames {
            let raw = from_log_frame(&f);
            let sc = to_socketcan(&raw).expect("valid frame");
            assert_eq!(to_log_frame(&from_socketcan(&sc)), f);
        }
        let bad = RawFrame { can_id: 0x10, len: 9, ..RawFrame::default() };
        assert!(to_socketcan(&bad).is_err());
    }
}
