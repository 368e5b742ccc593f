//! The kernel's ISO-TP sockets (`can-isotp`, in mainline Linux since 5.10)
//! as a tester's [`Transport`]: the kernel segments, paces and reassembles,
//! the tester sends and receives whole UDS messages. Through the
//! `socketcan-isotp` crate.

use crate::transport::{Transport, TransportError};
use firmware_core::isotp::IsoTpConfig;
use socketcan_isotp::{
    FlowControlOptions, IsoTpBehaviour, IsoTpOptions, IsoTpSocket, LinkLayerOptions, StandardId, TxFlags,
};
use std::io;
use std::os::fd::AsRawFd;
use std::time::Duration;

/// `CANFD_MTU`: a socket that carries CAN FD frames.
const CANFD_MTU: u8 = 72;
/// `CAN_MTU`.
const CAN_MTU: u8 = 16;

/// A kernel ISO-TP socket bound to one request and one response id.
pub struct KernelIsoTp {
    socket: IsoTpSocket,
    tx_dl: usize,
}

impl std::fmt::Debug for KernelIsoTp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "KernelIsoTp(fd {}, tx_dl {})", self.socket.as_raw_fd(), self.tx_dl)
    }
}

fn id(v: u32) -> io::Result<StandardId> {
    u16::try_from(v)
        .ok()
        .and_then(StandardId::new)
        .ok_or_else(|| io::Error::new(io::ErrorKind::InvalidInput, format!("{v:#X} is not an 11-bit id")))
}

impl KernelIsoTp {
    /// Opens `ifname`, sending on `tx_id` and receiving `rx_id`, frames of
    /// `cfg.tx_dl` bytes padded with `cfg`'s byte, answering the ECU's
    /// responses with `cfg`'s block size and STmin.
    ///
    /// # Errors
    /// No such interface, no `can-isotp` in the kernel (`modprobe can-isotp`),
    /// or an id over 11 bits.
    pub fn open(ifname: &str, tx_id: u32, rx_id: u32, cfg: IsoTpConfig) -> io::Result<Self> {
        let mut flags = IsoTpBehaviour::empty();
        if cfg.padding.is_some() {
            flags |= IsoTpBehaviour::CAN_ISOTP_TX_PADDING;
        }
        let pad = cfg.padding.unwrap_or(0);
        let opts = IsoTpOptions::new(flags, Duration::ZERO, 0, pad, pad, 0)
            .map_err(|e| io::Error::new(io::ErrorKind::InvalidInput, e.to_string()))?;
        let fc = FlowControlOptions::new(cfg.block_size, cfg.st_min.0, cfg.max_waits);
        let fd = cfg.tx_dl > 8;
        let ll = LinkLayerOptions::new(
            if fd { CANFD_MTU } else { CAN_MTU },
            cfg.tx_dl,
            if fd { TxFlags::CANFD_BRS } else { TxFlags::empty() },
        );
        let socket = IsoTpSocket::open_with_opts(ifname, id(rx_id)?, id(tx_id)?, Some(opts), Some(fc), Some(ll))
            .map_err(|e| match e {
                socketcan_isotp::Error::Io { source } if source.raw_os_error() == Some(libc::EPROTONOSUPPORT) => {
                    io::Error::new(source.kind(), format!("{source} (no can-isotp in this kernel: modprobe can-isotp)"))
                }
                socketcan_isotp::Error::Io { source } => source,
                socketcan_isotp::Error::Lookup { source } => {
                    io::Error::new(io::ErrorKind::NotFound, format!("{ifname}: {source}"))
                }
            })?;
        Ok(Self { socket, tx_dl: usize::from(cfg.tx_dl) })
    }
}

/// Frames a message of `len` bytes takes in frames of `tx_dl` bytes
/// (ISO 15765-2 §9.6: a single frame, or a first frame and consecutive
/// frames; the 32-bit first-frame length past 4095 bytes).
#[must_use]
pub fn frames_for(len: usize, tx_dl: usize) -> usize {
    let sf_max = if tx_dl > 8 { tx_dl - 2 } else { tx_dl - 1 };
    if len <= sf_max {
        return 1;
    }
    let ff = if len > 4095 { tx_dl - 6 } else { tx_dl - 2 };
    1 + (len - ff).div_ceil(tx_dl - 1)
}

impl Transport for KernelIsoTp {
    fn send_message(&mut self, msg: &[u8]) -> Result<usize, TransportError> {
        self.socket.write(msg)?;
        Ok(frames_for(msg.len(), self.tx_dl))
    }

    fn recv_message(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>, TransportError> {
        if !crate::port::wait_readable(self.socket.as_raw_fd(), timeout)? {
            return Ok(None);
        }
        Ok(Some(self.socket.read()?.to_vec()))
    }
}

#[cfg(test)]
mod tests {
    use super::frames_for;
    use firmware_core::isotp::{IsoTpConfig, Sender, TxStep};

    /// The count equals firmware-core's sender's, which the ECU's receiver
    /// takes (the kernel segments by the same standard).
    #[test]
    fn frame_counts_follow_the_segmentation() {
        for cfg in [IsoTpConfig::CLASSIC, IsoTpConfig::FD64] {
            for len in [1, 6, 7, 8, 62, 63, 100, 1024, 4095, 4096, 9000] {
                let msg = vec![0x36; len];
                let mut s = Sender::new(cfg, &msg).unwrap();
                let (mut n, mut now) = (0, 0_u64);
                loop {
                    match s.poll(now) {
                        TxStep::Send(_) => n += 1,
                        TxStep::AwaitFlowControl { .. } => s.on_flow_control(now, &[0x30, 0, 0]).unwrap(),
                        TxStep::Sleep { until_us } => now = until_us,
                        TxStep::Done => break,
                        TxStep::Failed(e) => panic!("{e}"),
                    }
                }
                assert_eq!(frames_for(len, usize::from(cfg.tx_dl)), n, "{len} bytes in {}-byte frames", cfg.tx_dl);
            }
        }
    }
}
