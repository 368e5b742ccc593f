//! What a tester's UDS needs from below: frames to and from one peer
//! ([`FrameLink`]: a SocketCAN port, an slcan line, channels in a test) or
//! whole messages ([`Transport`]: firmware-core's ISO-TP over a frame link,
//! or the kernel's ISO-TP sockets).

use firmware_core::isotp::IsoTpError;
use std::io;
use std::time::Duration;

/// Frames to and from one peer.
pub trait FrameLink {
    /// Sends one frame's data.
    ///
    /// # Errors
    /// The link failed.
    fn send(&mut self, data: &[u8]) -> io::Result<()>;
    /// The next frame from the peer within `timeout`.
    ///
    /// # Errors
    /// The link failed.
    fn recv(&mut self, timeout: Duration) -> io::Result<Option<Vec<u8>>>;
}

/// Why a message did not get across.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    /// The link failed.
    #[error("CAN link: {0}")]
    Io(#[from] io::Error),
    /// ISO-TP failed.
    #[error("{0}")]
    IsoTp(#[from] IsoTpError),
}

/// How a tester's requests and the ECU's responses travel: whole messages.
pub trait Transport {
    /// Sends one request; returns the CAN frames it took.
    ///
    /// # Errors
    /// [`TransportError`].
    fn send_message(&mut self, msg: &[u8]) -> Result<usize, TransportError>;
    /// The next whole message from the ECU within `timeout`.
    ///
    /// # Errors
    /// [`TransportError`].
    fn recv_message(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>, TransportError>;
}

impl<T: Transport + ?Sized> Transport for Box<T> {
    fn send_message(&mut self, msg: &[u8]) -> Result<usize, TransportError> {
        (**self).send_message(msg)
    }
    fn recv_message(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>, TransportError> {
        (**self).recv_message(timeout)
    }
}
