//! A CAN link through an slcan serial line: a USB–CAN adapter's tty
//! (CANable, USBtin, Lawicel CANUSB), or a socket carrying one (the ECU
//! image's UART under QEMU), in firmware-core's slcan codec.
//!
//! `--interface slcan:/dev/ttyACM0` (a tty, set raw here),
//! `slcan:unix:/run/ecu.sock` or `slcan:tcp:127.0.0.1:3333`. Opening sends
//! `C`, `S6` (500 kbit/s), for CAN FD `Y5` (2 Mbit/s data phase), then `O`;
//! an adapter's CR and BEL answers, its transmit acknowledgements (`z`,
//! `Z`) and other ids' frames are skipped while reading.

use crate::transport::FrameLink;
use firmware_core::slcan::{self, CanFrame, LineReader, Pushed};
use std::io::{self, Read, Write};
use std::os::fd::{AsRawFd, RawFd};
use std::time::{Duration, Instant};

/// The stream under the line.
#[derive(Debug)]
enum Stream {
    Tty(std::fs::File),
    Unix(std::os::unix::net::UnixStream),
    Tcp(std::net::TcpStream),
}

impl Stream {
    fn fd(&self) -> RawFd {
        match self {
            Self::Tty(f) => f.as_raw_fd(),
            Self::Unix(s) => s.as_raw_fd(),
            Self::Tcp(s) => s.as_raw_fd(),
        }
    }
    fn write_all(&mut self, b: &[u8]) -> io::Result<()> {
        match self {
            Self::Tty(f) => f.write_all(b),
            Self::Unix(s) => s.write_all(b),
            Self::Tcp(s) => s.write_all(b),
        }
    }
    fn read(&mut self, b: &mut [u8]) -> io::Result<usize> {
        match self {
            Self::Tty(f) => f.read(b),
            Self::Unix(s) => s.read(b),
            Self::Tcp(s) => s.read(b),
        }
    }
}

/// An slcan line as a [`FrameLink`]: sends on `tx_id`, takes frames of `rx_id`.
#[derive(Debug)]
pub struct SlcanLink {
    stream: Stream,
    lines: LineReader,
    buf: Vec<u8>,
    at: usize,
    tx_id: u32,
    rx_id: u32,
    /// Lines that were not slcan, and BEL answers.
    pub refused: u32,
}

/// Sets a tty raw (no echo, no line editing, 8N1), as an adapter needs.
fn make_raw(f: &std::fs::File) -> io::Result<()> {
    // SAFETY: a zeroed termios filled by tcgetattr on a valid descriptor,
    // changed by cfmakeraw and written back; no pointer outlives the calls.
    unsafe {
        let mut t: libc::termios = std::mem::zeroed();
        if libc::tcgetattr(f.as_raw_fd(), &raw mut t) != 0 {
            return Err(io::Error::last_os_error());
        }
        libc::cfmakeraw(&raw mut t);
        if libc::tcsetattr(f.as_raw_fd(), libc::TCSANOW, &raw const t) != 0 {
            return Err(io::Error::last_os_error());
        }
    }
    Ok(())
}

impl SlcanLink {
    /// Opens `spec` (what follows `slcan:`: a tty path, `unix:PATH` or
    /// `tcp:HOST:PORT`) and the channel on it.
    ///
    /// # Errors
    /// The line cannot be opened or written.
    pub fn open(spec: &str, tx_id: u32, rx_id: u32, fd: bool) -> io::Result<Self> {
        let stream = if let Some(path) = spec.strip_prefix("unix:") {
            Stream::Unix(std::os::unix::net::UnixStream::connect(path)?)
        } else if let Some(addr) = spec.strip_prefix("tcp:") {
            let s = std::net::TcpStream::connect(addr)?;
            s.set_nodelay(true)?;
            Stream::Tcp(s)
        } else {
            let f = std::fs::OpenOptions::new().read(true).write(true).open(spec)?;
            make_raw(&f)?;
            Stream::Tty(f)
        };
        let mut link = Self { stream, lines: LineReader::new(), buf: Vec::new(), at: 0, tx_id, rx_id, refused: 0 };
        let open: &[u8] = if fd { b"C\rS6\rY5\rO\r" } else { b"C\rS6\rO\r" };
        link.stream.write_all(open)?;
        Ok(link)
    }
}

impl FrameLink for SlcanLink {
    fn send(&mut self, data: &[u8]) -> io::Result<()> {
        let frame = CanFrame::new(self.tx_id, self.tx_id > 0x7FF, data).ok_or_else(|| {
            io::Error::new(io::ErrorKind::InvalidInput, format!("{} bytes are no CAN or CAN FD length", data.len()))
        })?;
        let mut line = [0_u8; slcan::MAX_LINE + 1];
        let n = slcan::emit(&frame, &mut line).map_err(|e| io::Error::new(io::ErrorKind::InvalidInput, e))?;
        self.stream.write_all(&line[..n])
    }

    fn recv(&mut self, timeout: Duration) -> io::Result<Option<Vec<u8>>> {
        let deadline = Instant::now() + timeout;
        loop {
            while self.at < self.buf.len() {
                let byte = self.buf[self.at];
                self.at += 1;
                if byte == slcan::NACK {
                    self.refused += 1;
                    continue;
                }
                match self.lines.push(byte) {
                    Pushed::Pending => {}
                    Pushed::TooLong => self.refused += 1,
                    Pushed::Line => match slcan::parse(self.lines.line()) {
                        Ok(slcan::Line::Frame(f, _)) if f.id == self.rx_id && !f.remote => {
                            return Ok(Some(f.data().to_vec()));
                        }
                        // Acknowledgements and other ids' traffic.
                        Ok(_) | Err(slcan::SlcanError::Empty | slcan::SlcanError::UnknownCommand('z' | 'Z')) => {}
                        Err(_) => self.refused += 1,
                    },
                }
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() || !crate::port::wait_readable(self.stream.fd(), left)? {
                return Ok(None);
            }
            self.buf.resize(4096, 0);
            let n = self.stream.read(&mut self.buf)?;
            if n == 0 {
                return Err(io::Error::new(io::ErrorKind::UnexpectedEof, "the slcan line closed"));
            }
            self.buf.truncate(n);
            self.at = 0;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::net::UnixListener;

    #[test]
    fn frames_cross_a_unix_socket_as_slcan_lines() {
        let dir = std::env::temp_dir().join(format!("slcan-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("line.sock");
        let _ = std::fs::remove_file(&path);
        let listener = UnixListener::bind(&path).unwrap();
        let peer = std::thread::spawn(move || {
            let (mut s, _) = listener.accept().unwrap();
            let mut got = vec![0_u8; 64];
            let mut n = 0;
            while !got[..n].ends_with(b"t7E03AABBCC\r") {
                n += s.read(&mut got[n..]).unwrap();
            }
            // An ack, a refusal, another id, a tx ack, then the answer.
            s.write_all(b"\r\x07t1231FF\rz\rt7E82C0FE\r").unwrap();
            got.truncate(n);
            got
        });
        let mut link = SlcanLink::open(&format!("unix:{}", path.display()), 0x7E0, 0x7E8, false).unwrap();
        link.send(&[0xAA, 0xBB, 0xCC]).unwrap();
        assert_eq!(link.recv(Duration::from_secs(5)).unwrap(), Some(vec![0xC0, 0xFE]));
        assert_eq!(link.refused, 1);
        assert_eq!(peer.join().unwrap(), b"C\rS6\rO\rt7E03AABBCC\r");
        assert!(link.recv(Duration::from_millis(50)).is_err(), "the peer closed the line");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
