//! UDS diagnostics over ISO-TP on a CAN link, both ends: the ECU's
//! ([`EcuDiag`]: firmware-core's ISO-TP receiver and UDS server) and the
//! tester's ([`Tester`]: the flash sequence `hugdrl flash` runs), over any
//! [`FrameLink`]: a SocketCAN port, or channels in a test.
//!
//! Addressing is ISO 15765-4's physical addressing of the first ECU:
//! requests on 0x7E0, responses on 0x7E8 (docs/ecu-update.md).

use crate::port::{payload, CanPort};
use crate::shm::{raw_flags, RawFrame};
use crate::slcan_link::SlcanLink;
pub use crate::transport::{FrameLink, Transport, TransportError};
use firmware_core::diag::Endpoint;
use firmware_core::isotp::{IsoTpConfig, IsoTpError, Receiver, RxEvent, Sender, TxStep};
use firmware_core::uds::{self, ImageVerifier, Slot, SlotStore, UdsServer};
use std::io;
use std::time::{Duration, Instant};

/// The tester's requests (ISO 15765-4: physical request to ECU #1).
pub const REQUEST_ID: u32 = 0x7E0;
/// The ECU's responses.
pub const RESPONSE_ID: u32 = 0x7E8;
/// The longest request the ECU reassembles: a TransferData block of the
/// size its RequestDownload response announces.
pub const MAX_REQUEST: usize = 4095;
/// How long a tester waits for a response (P2*server, 5 s: a busy ECU
/// answers 0x78 first, and an ECU under a loaded host can be late).
pub const RESPONSE_TIMEOUT: Duration = Duration::from_secs(5);

/// A SocketCAN port as a link: sends on `tx_id`, takes frames of `rx_id`.
#[derive(Debug)]
pub struct CanLink {
    port: CanPort,
    tx_id: u32,
    rx_id: u32,
    fd: bool,
}

impl CanLink {
    /// Opens `ifname` as the tester (`tx_id` [`REQUEST_ID`], `rx_id`
    /// [`RESPONSE_ID`]) or as the ECU (the other way round).
    ///
    /// # Errors
    /// The interface cannot be opened or filtered.
    pub fn open(ifname: &str, tx_id: u32, rx_id: u32) -> io::Result<Self> {
        let port = CanPort::open(ifname)?;
        port.set_id_filter(&[rx_id])?;
        Ok(Self { port, tx_id, rx_id, fd: false })
    }

    /// Sends every frame as CAN FD (with bit-rate switch), the short ones
    /// too: one connection keeps one frame format, and a peer on CAN FD (the
    /// kernel's ISO-TP socket among them) takes no classic frame.
    #[must_use]
    pub fn fd(self, fd: bool) -> Self {
        Self { fd, ..self }
    }
}

impl FrameLink for CanLink {
    fn send(&mut self, data: &[u8]) -> io::Result<()> {
        let mut raw =
            RawFrame { can_id: self.tx_id, len: u8::try_from(data.len()).unwrap_or(64), ..RawFrame::default() };
        if self.fd || data.len() > 8 {
            raw.flags = raw_flags::FDF | raw_flags::BRS;
        }
        raw.data.iter_mut().zip(data).for_each(|(d, s)| *d = *s);
        self.port.send(&raw)
    }

    fn recv(&mut self, timeout: Duration) -> io::Result<Option<Vec<u8>>> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(raw) = self.port.recv()? {
                if raw.can_id == self.rx_id {
                    return Ok(Some(payload(&raw).to_vec()));
                }
                continue;
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() || !self.port.wait_readable(left)? {
                return Ok(None);
            }
        }
    }
}

/// Signs `blob` with the key of `seed` (32 bytes): the image to download,
/// the blob followed by its Ed25519 signature.
#[must_use]
pub fn sign_image(blob: &[u8], seed: &[u8; 32]) -> Vec<u8> {
    let kp = ed25519_compact::KeyPair::from_seed(ed25519_compact::Seed::new(*seed));
    let mut image = blob.to_vec();
    image.extend_from_slice(kp.sk.sign(blob, None).as_ref());
    image
}

/// The public key of `seed`.
#[must_use]
pub fn public_key(seed: &[u8; 32]) -> [u8; 32] {
    *ed25519_compact::KeyPair::from_seed(ed25519_compact::Seed::new(*seed)).pk
}

/// A 32-byte key written as 64 hex digits (a key file's text, surrounding
/// whitespace allowed).
#[must_use]
pub fn parse_key(text: &str) -> Option<[u8; 32]> {
    let t = text.trim();
    let bytes: Option<Vec<u8>> =
        (0..t.len()).step_by(2).map(|i| t.get(i..i + 2).and_then(|h| u8::from_str_radix(h, 16).ok())).collect();
    bytes.and_then(|b| b.try_into().ok())
}

/// Bytes as lowercase hex digits (the key files' form).
#[must_use]
pub fn key_hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// A SecurityAccess secret: up to 8 hex digits, `0x` allowed.
#[must_use]
pub fn parse_secret(s: &str) -> Option<u32> {
    u32::from_str_radix(s.trim_start_matches("0x"), 16).ok()
}

/// A tester on `ifname` (classic frames, or 64-byte CAN FD ones): a
/// SocketCAN interface through the project's ISO-TP, `isotp:IFACE` through
/// the kernel's ISO-TP sockets (`can-isotp`, Linux ≥ 5.10), or `slcan:SPEC`
/// for an slcan line ([`SlcanLink::open`]).
///
/// # Errors
/// The interface or line cannot be opened.
pub fn open_tester(ifname: &str, fd: bool) -> io::Result<Tester<Box<dyn Transport>>> {
    let cfg = if fd { IsoTpConfig::FD64 } else { IsoTpConfig::CLASSIC };
    let transport: Box<dyn Transport> = if let Some(spec) = ifname.strip_prefix("slcan:") {
        Box::new(Frames::new(SlcanLink::open(spec, REQUEST_ID, RESPONSE_ID, fd)?, cfg))
    } else if let Some(iface) = ifname.strip_prefix("isotp:") {
        Box::new(crate::kernel_isotp::KernelIsoTp::open(iface, REQUEST_ID, RESPONSE_ID, cfg)?)
    } else {
        Box::new(Frames::new(CanLink::open(ifname, REQUEST_ID, RESPONSE_ID)?.fd(fd), cfg))
    };
    Ok(Tester::over(transport))
}

/// `a` or `b` (either case).
#[must_use]
pub fn parse_slot(s: &str) -> Option<Slot> {
    match s {
        "a" | "A" => Some(Slot::A),
        "b" | "B" => Some(Slot::B),
        _ => None,
    }
}

/// A new random key seed (the operating system's randomness).
#[must_use]
pub fn new_key_seed() -> [u8; 32] {
    *ed25519_compact::Seed::generate()
}

/// The ECU's signature check, the host's and the target's one: firmware-core's
/// panic-free Ed25519.
pub use firmware_core::ed25519::Ed25519Verifier;

/// Two slots in memory (the host `ecu`'s; the ECU image's are flash).
#[derive(Clone, Debug)]
pub struct RamSlots {
    slots: [Vec<u8>; 2],
}

impl RamSlots {
    /// Two erased slots of `capacity` bytes each.
    #[must_use]
    pub fn new(capacity: usize) -> Self {
        Self { slots: [vec![0xFF; capacity], vec![0xFF; capacity]] }
    }

    fn index(slot: Slot) -> usize {
        match slot {
            Slot::A => 0,
            Slot::B => 1,
        }
    }
}

impl SlotStore for RamSlots {
    fn capacity(&self) -> usize {
        self.slots[0].len()
    }
    fn erase(&mut self, slot: Slot) -> Result<(), uds::StoreError> {
        self.slots[Self::index(slot)].fill(0xFF);
        Ok(())
    }
    fn write(&mut self, slot: Slot, offset: usize, data: &[u8]) -> Result<(), uds::StoreError> {
        let s = &mut self.slots[Self::index(slot)];
        s.get_mut(offset..offset.saturating_add(data.len())).ok_or(uds::StoreError)?.copy_from_slice(data);
        Ok(())
    }
    fn read(&self, slot: Slot) -> &[u8] {
        &self.slots[Self::index(slot)]
    }
}

/// The ECU's side: firmware-core's endpoint (ISO-TP reassembly and the UDS
/// server), its frames as vectors.
#[derive(Debug)]
pub struct EcuDiag<S, V, const N: usize>(Box<Endpoint<S, V, N, MAX_REQUEST>>);

impl<S: SlotStore, V: ImageVerifier, const N: usize> EcuDiag<S, V, N> {
    /// The ECU's endpoint with `cfg` (its block size and STmin answer a
    /// first frame) around `server`.
    pub fn new(cfg: IsoTpConfig, server: UdsServer<S, V, N>) -> Self {
        Self(Box::new(Endpoint::new(cfg, server)))
    }

    /// One received frame at `now_us`; returns the frames to send.
    pub fn on_frame(&mut self, now_us: u64, data: &[u8], entropy: u32) -> Vec<Vec<u8>> {
        self.0.on_frame(now_us, data, entropy).iter().map(|f| f.data().to_vec()).collect()
    }
}

impl<S, V, const N: usize> std::ops::Deref for EcuDiag<S, V, N> {
    type Target = Endpoint<S, V, N, MAX_REQUEST>;
    fn deref(&self) -> &Self::Target {
        &self.0
    }
}

impl<S, V, const N: usize> std::ops::DerefMut for EcuDiag<S, V, N> {
    fn deref_mut(&mut self) -> &mut Self::Target {
        &mut self.0
    }
}

/// Why a flash failed.
#[derive(Debug, thiserror::Error)]
pub enum FlashError {
    /// The link failed.
    #[error("CAN link: {0}")]
    Io(#[from] io::Error),
    /// The transport failed.
    #[error("{service}: {source}")]
    Transport {
        /// The request under way.
        service: &'static str,
        /// ISO-TP's error.
        source: IsoTpError,
    },
    /// No response in time.
    #[error("{service}: no response within {:.1} s (is the ECU on the bus, on ids 0x7E0/0x7E8?)", waited.as_secs_f64())]
    Timeout {
        /// The request under way.
        service: &'static str,
        /// How long the tester waited.
        waited: Duration,
    },
    /// A negative response.
    #[error("{service}: the ECU refused with 0x{nrc:02X} {}", nrc_meaning(*nrc))]
    Negative {
        /// The request.
        service: &'static str,
        /// The negative response code.
        nrc: u8,
    },
    /// A response that is not the request's.
    #[error("{service}: unexpected response {bytes:02X?}")]
    Unexpected {
        /// The request.
        service: &'static str,
        /// What came.
        bytes: Vec<u8>,
    },
    /// The check routine found the image bad.
    #[error("the ECU's check refused the image: {0} (the active weights keep driving)")]
    Check(&'static str),
}

/// What a negative response code means (ISO 14229-1 Annex A), as a tester
/// prints it.
#[must_use]
pub fn nrc_meaning(nrc: u8) -> &'static str {
    match nrc {
        0x11 => "serviceNotSupported",
        0x12 => "subFunctionNotSupported",
        0x13 => "incorrectMessageLengthOrInvalidFormat",
        0x22 => "conditionsNotCorrect",
        0x24 => "requestSequenceError",
        0x31 => "requestOutOfRange",
        0x33 => "securityAccessDenied (no valid key was sent)",
        0x35 => "invalidKey (is --secret the ECU's?)",
        0x36 => "exceededNumberOfAttempts",
        0x37 => "requiredTimeDelayNotExpired (wait 10 s after three wrong keys)",
        0x70 => "uploadDownloadNotAccepted (the active slot, an image too big, or an activation pending)",
        0x71 => "transferDataSuspended",
        0x72 => "generalProgrammingFailure",
        0x73 => "wrongBlockSequenceCounter",
        0x78 => "requestCorrectlyReceived-ResponsePending",
        0x7E => "subFunctionNotSupportedInActiveSession",
        0x7F => "serviceNotSupportedInActiveSession",
        _ => "(not an ISO 14229-1 code this ECU sends)",
    }
}

/// What a flash did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FlashReport {
    /// Image bytes sent.
    pub bytes: usize,
    /// TransferData requests.
    pub blocks: usize,
    /// CAN frames sent.
    pub frames: usize,
    /// The time it took.
    pub elapsed: Duration,
}

/// firmware-core's ISO-TP over a [`FrameLink`].
#[derive(Debug)]
pub struct Frames<L> {
    link: L,
    cfg: IsoTpConfig,
    start: Instant,
}

impl<L: FrameLink> Frames<L> {
    /// Messages over `link` in frames of `cfg.tx_dl` bytes.
    pub fn new(link: L, cfg: IsoTpConfig) -> Self {
        Self { link, cfg, start: Instant::now() }
    }

    fn now_us(&self) -> u64 {
        u64::try_from(self.start.elapsed().as_micros()).unwrap_or(u64::MAX)
    }
}

impl<L: FrameLink> Transport for Frames<L> {
    fn send_message(&mut self, msg: &[u8]) -> Result<usize, TransportError> {
        let mut s = Sender::new(self.cfg, msg)?;
        let mut frames = 0;
        loop {
            match s.poll(self.now_us()) {
                TxStep::Send(f) => {
                    self.link.send(f.data())?;
                    s.confirm(self.now_us());
                    frames += 1;
                }
                TxStep::AwaitFlowControl { until_us } => {
                    let wait = Duration::from_micros(until_us.saturating_sub(self.now_us()));
                    if let Some(fc) = self.link.recv(wait)? {
                        s.on_flow_control(self.now_us(), &fc)?;
                    } // else the next poll reports N_Bs
                }
                TxStep::Sleep { until_us } => {
                    std::thread::sleep(Duration::from_micros(until_us.saturating_sub(self.now_us())));
                }
                TxStep::Done => return Ok(frames),
                TxStep::Failed(e) => return Err(e.into()),
            }
        }
    }

    fn recv_message(&mut self, timeout: Duration) -> Result<Option<Vec<u8>>, TransportError> {
        let mut rx = Receiver::<64>::new(self.cfg);
        let deadline = Instant::now() + timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let Some(frame) = self.link.recv(left)? else { return Ok(None) };
            if rx.on_frame(self.now_us(), &frame).event == RxEvent::Complete {
                return Ok(Some(rx.message().to_vec()));
            }
        }
    }
}

/// The tester's side: UDS requests over a [`Transport`].
#[derive(Debug)]
pub struct Tester<T> {
    transport: T,
    frames: usize,
    timeout: Duration,
}

impl<L: FrameLink> Tester<Frames<L>> {
    /// A tester sending frames of `cfg.tx_dl` bytes over `link`.
    pub fn new(link: L, cfg: IsoTpConfig) -> Self {
        Self::over(Frames::new(link, cfg))
    }

    /// The link, the tester done.
    pub fn into_link(self) -> L {
        self.transport.link
    }
}

impl<T: Transport> Tester<T> {
    /// A tester over `transport`.
    pub fn over(transport: T) -> Self {
        Self { transport, frames: 0, timeout: RESPONSE_TIMEOUT }
    }

    /// Waits `timeout` for each response instead of [`RESPONSE_TIMEOUT`].
    #[must_use]
    pub fn with_timeout(self, timeout: Duration) -> Self {
        Self { timeout, ..self }
    }

    /// One request and its response (waiting out 0x78 response-pending).
    ///
    /// # Errors
    /// [`FlashError`]; a negative response is [`FlashError::Negative`].
    pub fn request(&mut self, service: &'static str, req: &[u8]) -> Result<Vec<u8>, FlashError> {
        let failed = |e: TransportError| match e {
            TransportError::Io(e) => FlashError::Io(e),
            TransportError::IsoTp(source) => FlashError::Transport { service, source },
        };
        self.frames += self.transport.send_message(req).map_err(failed)?;
        let deadline = Instant::now() + self.timeout;
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            let Some(r) = self.transport.recv_message(left).map_err(failed)? else {
                return Err(FlashError::Timeout { service, waited: self.timeout });
            };
            match r.as_slice() {
                [uds::sid::NEGATIVE, _, 0x78] => continue,
                [uds::sid::NEGATIVE, s, nrc] if Some(s) == req.first() => {
                    return Err(FlashError::Negative { service, nrc: *nrc })
                }
                [sid, ..] if Some(&sid.wrapping_sub(0x40)) == req.first() => return Ok(r),
                _ => return Err(FlashError::Unexpected { service, bytes: r }),
            }
        }
    }

    /// The default session, then the programming session unlocked with
    /// `secret`'s key for the ECU's seed. The default session first: it
    /// drops what an interrupted download left on the ECU (a transfer under
    /// way, an unlocked state).
    ///
    /// # Errors
    /// [`FlashError`] naming the step.
    pub fn unlock(&mut self, secret: u32) -> Result<(), FlashError> {
        self.request("DiagnosticSessionControl (default)", &[uds::sid::SESSION, 0x01])?;
        self.request("DiagnosticSessionControl (programming)", &[uds::sid::SESSION, 0x02])?;
        let seed = self.request("SecurityAccess (seed)", &[uds::sid::SECURITY, 0x01])?;
        let seed = match seed.as_slice() {
            [0x67, 0x01, a, b, c, d] => u32::from_be_bytes([*a, *b, *c, *d]),
            _ => return Err(FlashError::Unexpected { service: "SecurityAccess (seed)", bytes: seed }),
        };
        if seed != 0 {
            let k = uds::security_key(secret, seed).to_be_bytes();
            self.request("SecurityAccess (key)", &[uds::sid::SECURITY, 0x02, k[0], k[1], k[2], k[3]])?;
        }
        Ok(())
    }

    /// RequestDownload of `size` bytes into `slot`; returns the image bytes
    /// each TransferData may carry (the ECU's block length less the service
    /// id and the counter).
    ///
    /// # Errors
    /// [`FlashError`].
    pub fn request_download(&mut self, slot: Slot, size: usize) -> Result<usize, FlashError> {
        let address = match slot {
            Slot::A => 0_u32,
            Slot::B => 1,
        };
        let size = u32::try_from(size).unwrap_or(u32::MAX).to_be_bytes();
        let mut req = vec![uds::sid::DOWNLOAD, 0x00, 0x44];
        req.extend_from_slice(&address.to_be_bytes());
        req.extend_from_slice(&size);
        let r = self.request("RequestDownload", &req)?;
        match r.as_slice() {
            [0x74, 0x20, hi, lo] => Ok(usize::from(u16::from_be_bytes([*hi, *lo])).saturating_sub(2).max(1)),
            _ => Err(FlashError::Unexpected { service: "RequestDownload", bytes: r }),
        }
    }

    /// One TransferData request: block `counter` carrying `part`.
    ///
    /// # Errors
    /// [`FlashError`].
    pub fn transfer(&mut self, counter: u8, part: &[u8]) -> Result<(), FlashError> {
        self.request("TransferData", &transfer_request(counter, part)).map(|_| ())
    }

    /// Downloads `image` (blob + signature) into `slot`, has the ECU check
    /// it and activate it at its next boundary; `progress(done, total)`
    /// after each block.
    ///
    /// # Errors
    /// [`FlashError`] naming the step.
    pub fn flash(
        &mut self,
        image: &[u8],
        slot: Slot,
        secret: u32,
        mut progress: impl FnMut(usize, usize),
    ) -> Result<FlashReport, FlashError> {
        let start = Instant::now();
        self.frames = 0;
        self.unlock(secret)?;
        let chunk = self.request_download(slot, image.len())?;
        let mut counter = 1_u8;
        let mut blocks = 0;
        for (k, part) in image.chunks(chunk).enumerate() {
            self.transfer(counter, part)?;
            counter = counter.wrapping_add(1);
            blocks += 1;
            progress((k * chunk + part.len()).min(image.len()), image.len());
        }
        self.request("RequestTransferExit", &[uds::sid::EXIT])?;
        let [hi, lo] = uds::routine::CHECK.to_be_bytes();
        let r = self.request("RoutineControl (check)", &[uds::sid::ROUTINE, 0x01, hi, lo])?;
        match r.last() {
            Some(0) => {}
            Some(1) => return Err(FlashError::Check("its signature does not verify under the ECU's key")),
            Some(2) => return Err(FlashError::Check("the blob fails its CRC or layout checks")),
            _ => return Err(FlashError::Unexpected { service: "RoutineControl (check)", bytes: r }),
        }
        let [hi, lo] = uds::routine::ACTIVATE.to_be_bytes();
        self.request("RoutineControl (activate)", &[uds::sid::ROUTINE, 0x01, hi, lo])?;
        Ok(FlashReport { bytes: image.len(), blocks, frames: self.frames, elapsed: start.elapsed() })
    }
}

/// A TransferData request: the service id, block `counter`, `part`.
#[must_use]
pub fn transfer_request(counter: u8, part: &[u8]) -> Vec<u8> {
    let mut req = Vec::with_capacity(part.len() + 2);
    req.extend_from_slice(&[uds::sid::TRANSFER, counter]);
    req.extend_from_slice(part);
    req
}

#[cfg(test)]
pub(crate) mod tests;
