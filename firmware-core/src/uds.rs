//! A UDS (ISO 14229-1) server for downloading weights into two slots (A/B),
//! over [`crate::isotp`]: the services of a flash sequence and no others.
//!
//! | service | SID | what it does here |
//! |---|---|---|
//! | DiagnosticSessionControl | 0x10 | 01 default, 02 programming, 03 extended |
//! | ECUReset | 0x11 | 01 hard reset: default session, locked, download dropped |
//! | SecurityAccess | 0x27 | 01 request seed, 02 send key |
//! | RoutineControl | 0x31 | start FF01 (check the downloaded image), start 0201 (activate it) |
//! | RequestDownload | 0x34 | into the inactive slot, which is erased |
//! | TransferData | 0x36 | blocks in sequence (a repeated block is acknowledged, not rewritten) |
//! | RequestTransferExit | 0x37 | after the last byte |
//! | TesterPresent | 0x3E | keeps a non-default session (S3) |
//!
//! An image is the weight blob followed by its 64-byte Ed25519 signature.
//! The check routine verifies the signature (the caller's
//! [`ImageVerifier`]: the key is the ECU's configuration) and the blob
//! (its CRC and layout, as [`crate::policy::Policy::from_bytes`] checks);
//! activation is allowed only after a passed check, and takes effect when
//! the runtime calls [`UdsServer::take_activation`] at a control-step
//! boundary. Until then, and after any failure, the active slot drives.
//! A download never touches the active slot, so a reset or a power loss
//! mid-download leaves it as it was.

use crate::crc::crc32;
use crate::wire::policy_status::{UpdateResult, UpdateStatus};

/// Service identifiers.
pub mod sid {
    /// DiagnosticSessionControl.
    pub const SESSION: u8 = 0x10;
    /// ECUReset.
    pub const RESET: u8 = 0x11;
    /// SecurityAccess.
    pub const SECURITY: u8 = 0x27;
    /// RoutineControl.
    pub const ROUTINE: u8 = 0x31;
    /// RequestDownload.
    pub const DOWNLOAD: u8 = 0x34;
    /// TransferData.
    pub const TRANSFER: u8 = 0x36;
    /// RequestTransferExit.
    pub const EXIT: u8 = 0x37;
    /// TesterPresent.
    pub const TESTER_PRESENT: u8 = 0x3E;
    /// A negative response's first byte.
    pub const NEGATIVE: u8 = 0x7F;
}

/// Routine identifiers.
pub mod routine {
    /// CheckProgrammingDependencies (ISO 14229-1 Annex F): the image's
    /// signature and blob.
    pub const CHECK: u16 = 0xFF01;
    /// Activate the checked image at the next control-step boundary (in the
    /// vehicle-manufacturer range).
    pub const ACTIVATE: u16 = 0x0201;
}

/// Negative response codes (ISO 14229-1 Annex A).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum Nrc {
    /// 0x11.
    ServiceNotSupported = 0x11,
    /// 0x12.
    SubFunctionNotSupported = 0x12,
    /// 0x13.
    IncorrectLength = 0x13,
    /// 0x22.
    ConditionsNotCorrect = 0x22,
    /// 0x24.
    RequestSequenceError = 0x24,
    /// 0x31.
    RequestOutOfRange = 0x31,
    /// 0x33.
    SecurityAccessDenied = 0x33,
    /// 0x35.
    InvalidKey = 0x35,
    /// 0x36.
    ExceededNumberOfAttempts = 0x36,
    /// 0x37.
    RequiredTimeDelayNotExpired = 0x37,
    /// 0x70.
    UploadDownloadNotAccepted = 0x70,
    /// 0x71.
    TransferDataSuspended = 0x71,
    /// 0x72.
    GeneralProgrammingFailure = 0x72,
    /// 0x73.
    WrongBlockSequenceCounter = 0x73,
    /// 0x7F.
    ServiceNotSupportedInActiveSession = 0x7F,
}

/// A weight slot.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Slot {
    /// Slot A (memory address 0 in RequestDownload).
    A,
    /// Slot B (memory address 1).
    B,
}

impl Slot {
    /// The other slot.
    #[must_use]
    pub const fn other(self) -> Self {
        match self {
            Self::A => Self::B,
            Self::B => Self::A,
        }
    }
}

/// A slot store could not be written.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
#[error("slot store: write failed")]
pub struct StoreError;

/// Where the slots live: RAM on the host, flash partitions on the ECU.
pub trait SlotStore {
    /// Bytes one slot holds.
    fn capacity(&self) -> usize;
    /// Erases `slot`.
    ///
    /// # Errors
    /// [`StoreError`].
    fn erase(&mut self, slot: Slot) -> Result<(), StoreError>;
    /// Writes `data` at `offset` of `slot`.
    ///
    /// # Errors
    /// [`StoreError`], also for bytes past the capacity.
    fn write(&mut self, slot: Slot, offset: usize, data: &[u8]) -> Result<(), StoreError>;
    /// The slot's bytes (its whole capacity).
    fn read(&self, slot: Slot) -> &[u8];
}

/// Checks an image's signature over its blob.
pub trait ImageVerifier {
    /// Whether `signature` is valid over `blob` under the ECU's key.
    fn verify(&self, blob: &[u8], signature: &[u8; SIGNATURE_LEN]) -> bool;
}

impl<V: ImageVerifier + ?Sized> ImageVerifier for &V {
    fn verify(&self, blob: &[u8], signature: &[u8; SIGNATURE_LEN]) -> bool {
        (**self).verify(blob, signature)
    }
}

/// Bytes of the signature closing an image.
pub const SIGNATURE_LEN: usize = 64;

/// Server settings.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct UdsConfig {
    /// The secret of the seed/key exchange (key = CRC-32 of the secret's
    /// four bytes then the seed's, big-endian): it gates the download; the
    /// image's authenticity is its signature's.
    pub secret: u32,
    /// P2server, ms (the response time a tester may expect).
    pub p2_ms: u16,
    /// P2*server, ms (after a pending response).
    pub p2_star_ms: u32,
    /// S3server: a non-default session without requests for this long
    /// falls back to the default session, µs (ISO 14229-2: 5 s).
    pub s3_us: u64,
    /// Wrong keys before the delay.
    pub max_attempts: u8,
    /// The delay after too many wrong keys, µs.
    pub lockout_us: u64,
    /// The longest TransferData request (SID, counter and data), bytes.
    pub max_block: u16,
}

impl UdsConfig {
    /// The defaults: P2 50 ms, P2* 5 s, S3 5 s, 3 attempts then 10 s, blocks
    /// of 4095 bytes (an ISO-TP first frame's 12-bit length).
    pub const DEFAULT: Self = Self {
        secret: 0,
        p2_ms: 50,
        p2_star_ms: 5000,
        s3_us: 5_000_000,
        max_attempts: 3,
        lockout_us: 10_000_000,
        max_block: 4095,
    };
}

/// A response (the positive ones here are at most 8 bytes).
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct Response {
    bytes: [u8; 8],
    len: u8,
}

impl core::fmt::Debug for Response {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "Response({:02X?})", self.data())
    }
}

impl Response {
    fn of(b: &[u8]) -> Self {
        let mut bytes = [0; 8];
        let mut len = 0_u8;
        for (d, s) in bytes.iter_mut().zip(b) {
            *d = *s;
            len = len.saturating_add(1);
        }
        Self { bytes, len }
    }

    fn negative(service: u8, nrc: Nrc) -> Self {
        Self::of(&[sid::NEGATIVE, service, nrc as u8])
    }

    /// Its bytes.
    #[must_use]
    pub fn data(&self) -> &[u8] {
        self.bytes.get(..usize::from(self.len)).unwrap_or(&[])
    }

    /// The negative response code, if it is one.
    #[must_use]
    pub fn nrc(&self) -> Option<u8> {
        match self.data() {
            [sid::NEGATIVE, _, nrc] => Some(*nrc),
            _ => None,
        }
    }
}

/// The SecurityAccess key for `seed` under `secret`: CRC-32 of the
/// secret's four bytes then the seed's, big-endian (a tester computes it
/// the same way).
#[must_use]
pub fn security_key(secret: u32, seed: u32) -> u32 {
    let [a, b, c, d] = secret.to_be_bytes();
    let [e, f, g, h] = seed.to_be_bytes();
    crc32(&[a, b, c, d, e, f, g, h])
}

/// The diagnostic session.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Session {
    /// 01.
    Default,
    /// 02.
    Programming,
    /// 03.
    Extended,
}

/// What the last check of a downloaded image found.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum CheckResult {
    /// Signature and blob valid.
    Valid,
    /// The signature does not verify.
    BadSignature,
    /// The blob fails its CRC or layout checks.
    BadBlob,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Security {
    Locked,
    SeedSent(u32),
    Unlocked,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Download {
    None,
    Transferring { slot: Slot, size: usize, done: usize, counter: u8 },
    Complete { slot: Slot, size: usize },
    Checked { slot: Slot, size: usize, result: CheckResult },
}

/// What the server has seen, for POLICY_STATUS and the logs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct UdsStats {
    /// Negative responses sent.
    pub negative: u32,
    /// Wrong keys.
    pub wrong_keys: u32,
    /// Images that failed their check.
    pub failed_checks: u32,
    /// Images activated.
    pub activations: u32,
    /// Downloads dropped before completion (reset, session change, S3).
    pub dropped: u32,
}

/// The server.
#[derive(Debug)]
pub struct UdsServer<S, V, const N: usize> {
    cfg: UdsConfig,
    store: S,
    verifier: V,
    session: Session,
    security: Security,
    attempts: u8,
    locked_until_us: u64,
    last_request_us: u64,
    download: Download,
    active: Slot,
    pending: Option<(Slot, usize)>,
    reset: bool,
    update: UpdateStatus,
    /// What it has seen.
    pub stats: UdsStats,
}

impl<S: SlotStore, V: ImageVerifier, const N: usize> UdsServer<S, V, N> {
    /// A server over `store` whose `active` slot drives (the ECU's persisted
    /// choice); `N` is the policy scratch the blob must fit.
    pub fn new(cfg: UdsConfig, store: S, verifier: V, active: Slot) -> Self {
        Self {
            cfg,
            store,
            verifier,
            session: Session::Default,
            security: Security::Locked,
            attempts: 0,
            locked_until_us: 0,
            last_request_us: 0,
            download: Download::None,
            active,
            pending: None,
            reset: false,
            update: UpdateStatus::NONE,
            stats: UdsStats::default(),
        }
    }

    /// The slot that drives.
    #[must_use]
    pub const fn active(&self) -> Slot {
        self.active
    }

    /// The last update event and their count, for POLICY_STATUS byte 15.
    #[must_use]
    pub const fn update_status(&self) -> UpdateStatus {
        self.update
    }

    /// Records that a diagnostic request's ISO-TP message failed (the
    /// endpoint in front of the server calls this).
    pub fn note_transport_failure(&mut self) {
        self.update.record(UpdateResult::TransportFailed);
    }

    /// The session.
    #[must_use]
    pub const fn session(&self) -> Session {
        self.session
    }

    /// The store.
    #[must_use]
    pub const fn store(&self) -> &S {
        &self.store
    }

    /// The store, to write beside the slots (the runtime's boot record,
    /// [`crate::boot`], after [`UdsServer::take_activation`]).
    pub fn store_mut(&mut self) -> &mut S {
        &mut self.store
    }

    /// The store, the server ended (the runtime reads the activated slot).
    pub fn into_store(self) -> S {
        self.store
    }

    /// Applies S3 at `now_us`: a silent non-default session ends.
    pub fn poll(&mut self, now_us: u64) {
        if self.session != Session::Default && now_us.saturating_sub(self.last_request_us) > self.cfg.s3_us {
            self.fall_back();
        }
    }

    /// The slot to switch to and its blob's length (the image without its
    /// signature), once, at a control-step boundary.
    pub fn take_activation(&mut self) -> Option<(Slot, usize)> {
        let (slot, len) = self.pending.take()?;
        self.active = slot;
        self.stats.activations = self.stats.activations.saturating_add(1);
        self.update.record(UpdateResult::Activated);
        Some((slot, len))
    }

    /// Whether an ECUReset was accepted since the last call: the runtime
    /// resets after sending its response (ISO 14229-1 §11.2).
    pub fn take_reset(&mut self) -> bool {
        core::mem::take(&mut self.reset)
    }

    /// Handles one request received at `now_us`; `entropy` seeds a
    /// SecurityAccess seed. `None`: no response (suppressed).
    pub fn handle(&mut self, now_us: u64, request: &[u8], entropy: u32) -> Option<Response> {
        self.last_request_us = now_us;
        let (&service, body) = request.split_first()?;
        let r = match service {
            sid::SESSION => self.session_control(body),
            sid::RESET => self.reset(body),
            sid::SECURITY => self.security_access(now_us, body, entropy),
            sid::DOWNLOAD => self.request_download(body),
            sid::TRANSFER => self.transfer_data(request.len(), body),
            sid::EXIT => self.transfer_exit(body),
            sid::ROUTINE => self.routine_control(body),
            sid::TESTER_PRESENT => match body {
                [sub] if sub & 0x7F == 0 => Ok((sub & 0x80 == 0).then(|| Response::of(&[0x7E, 0]))),
                [_] => Err(Nrc::SubFunctionNotSupported),
                _ => Err(Nrc::IncorrectLength),
            },
            _ => Err(Nrc::ServiceNotSupported),
        };
        match r {
            Ok(resp) => resp,
            Err(nrc) => {
                self.stats.negative = self.stats.negative.saturating_add(1);
                Some(Response::negative(service, nrc))
            }
        }
    }

    /// To the default session: locked, a download dropped.
    fn fall_back(&mut self) {
        self.session = Session::Default;
        self.security = Security::Locked;
        if let Download::Transferring { .. } = self.download {
            self.stats.dropped = self.stats.dropped.saturating_add(1);
            self.update.record(UpdateResult::Dropped);
        }
        self.download = Download::None;
    }

    fn session_control(&mut self, body: &[u8]) -> Result<Option<Response>, Nrc> {
        let [sub] = body else { return Err(Nrc::IncorrectLength) };
        let session = match sub & 0x7F {
            1 => Session::Default,
            2 => Session::Programming,
            3 => Session::Extended,
            _ => return Err(Nrc::SubFunctionNotSupported),
        };
        // Every session change but to itself relocks and drops a download.
        if session != self.session || session == Session::Default {
            self.fall_back();
        }
        self.session = session;
        let [p2_hi, p2_lo] = self.cfg.p2_ms.to_be_bytes();
        let p2_star = u16::try_from(self.cfg.p2_star_ms.div_ceil(10)).unwrap_or(u16::MAX);
        let [s_hi, s_lo] = p2_star.to_be_bytes();
        Ok((sub & 0x80 == 0).then(|| Response::of(&[0x50, sub & 0x7F, p2_hi, p2_lo, s_hi, s_lo])))
    }

    fn reset(&mut self, body: &[u8]) -> Result<Option<Response>, Nrc> {
        let [sub] = body else { return Err(Nrc::IncorrectLength) };
        if sub & 0x7F != 1 {
            return Err(Nrc::SubFunctionNotSupported);
        }
        self.fall_back();
        self.pending = None;
        self.reset = true;
        Ok((sub & 0x80 == 0).then(|| Response::of(&[0x51, 1])))
    }

    fn security_access(&mut self, now_us: u64, body: &[u8], entropy: u32) -> Result<Option<Response>, Nrc> {
        if self.session == Session::Default {
            return Err(Nrc::ServiceNotSupportedInActiveSession);
        }
        match body {
            [1] => {
                if now_us < self.locked_until_us {
                    return Err(Nrc::RequiredTimeDelayNotExpired);
                }
                // Unlocked: the seed is zero (ISO 14229-1 §10.4).
                let seed = if self.security == Security::Unlocked { 0 } else { entropy | 1 };
                if self.security != Security::Unlocked {
                    self.security = Security::SeedSent(seed);
                }
                let [a, b, c, d] = seed.to_be_bytes();
                Ok(Some(Response::of(&[0x67, 1, a, b, c, d])))
            }
            [2, a, b, c, d] => {
                let Security::SeedSent(seed) = self.security else { return Err(Nrc::RequestSequenceError) };
                if u32::from_be_bytes([*a, *b, *c, *d]) == security_key(self.cfg.secret, seed) {
                    self.security = Security::Unlocked;
                    self.attempts = 0;
                    return Ok(Some(Response::of(&[0x67, 2])));
                }
                self.stats.wrong_keys = self.stats.wrong_keys.saturating_add(1);
                self.update.record(UpdateResult::AccessRefused);
                self.attempts = self.attempts.saturating_add(1);
                self.security = Security::Locked;
                if self.attempts >= self.cfg.max_attempts {
                    self.attempts = 0;
                    self.locked_until_us = now_us.saturating_add(self.cfg.lockout_us);
                    return Err(Nrc::ExceededNumberOfAttempts);
                }
                Err(Nrc::InvalidKey)
            }
            [1 | 2, ..] => Err(Nrc::IncorrectLength),
            _ => Err(Nrc::SubFunctionNotSupported),
        }
    }

    fn programming(&self) -> Result<(), Nrc> {
        if self.session != Session::Programming {
            return Err(Nrc::ServiceNotSupportedInActiveSession);
        }
        if self.security != Security::Unlocked {
            return Err(Nrc::SecurityAccessDenied);
        }
        Ok(())
    }

    fn request_download(&mut self, body: &[u8]) -> Result<Option<Response>, Nrc> {
        // dataFormatIdentifier 00 (neither compressed nor encrypted),
        // addressAndLengthFormatIdentifier 44: 4-byte address and size.
        let [dfi, alfi, a0, a1, a2, a3, s0, s1, s2, s3] = body else { return Err(Nrc::IncorrectLength) };
        // A download asked for without SecurityAccess is an access refused
        // as a wrong key is (POLICY_STATUS shows the attempt).
        if let Err(nrc) = self.programming() {
            if nrc == Nrc::SecurityAccessDenied {
                self.update.record(UpdateResult::AccessRefused);
            }
            return Err(nrc);
        }
        if *dfi != 0 || *alfi != 0x44 {
            return Err(Nrc::RequestOutOfRange);
        }
        if matches!(self.download, Download::Transferring { .. }) {
            return Err(Nrc::ConditionsNotCorrect);
        }
        let slot = match u32::from_be_bytes([*a0, *a1, *a2, *a3]) {
            0 => Slot::A,
            1 => Slot::B,
            _ => return Err(Nrc::RequestOutOfRange),
        };
        let size = usize::try_from(u32::from_be_bytes([*s0, *s1, *s2, *s3])).unwrap_or(usize::MAX);
        if slot == self.active || self.pending.is_some() {
            return Err(Nrc::UploadDownloadNotAccepted);
        }
        if size <= SIGNATURE_LEN || size > self.store.capacity() {
            return Err(Nrc::UploadDownloadNotAccepted);
        }
        self.store.erase(slot).map_err(|_| Nrc::GeneralProgrammingFailure)?;
        self.download = Download::Transferring { slot, size, done: 0, counter: 1 };
        let [m_hi, m_lo] = self.cfg.max_block.to_be_bytes();
        Ok(Some(Response::of(&[0x74, 0x20, m_hi, m_lo])))
    }

    fn transfer_data(&mut self, request_len: usize, body: &[u8]) -> Result<Option<Response>, Nrc> {
        let Some((&counter, data)) = body.split_first() else { return Err(Nrc::IncorrectLength) };
        self.programming()?;
        let Download::Transferring { slot, size, done, counter: want } = self.download else {
            return Err(Nrc::RequestSequenceError);
        };
        if request_len > usize::from(self.cfg.max_block) || data.is_empty() {
            return Err(Nrc::IncorrectLength);
        }
        // The block before, sent again (its response was lost): acknowledged.
        if counter == want.wrapping_sub(1) && done > 0 {
            return Ok(Some(Response::of(&[0x76, counter])));
        }
        if counter != want {
            return Err(Nrc::WrongBlockSequenceCounter);
        }
        let end = done.saturating_add(data.len());
        if end > size {
            return Err(Nrc::TransferDataSuspended);
        }
        self.store.write(slot, done, data).map_err(|_| Nrc::GeneralProgrammingFailure)?;
        self.download = Download::Transferring { slot, size, done: end, counter: want.wrapping_add(1) };
        Ok(Some(Response::of(&[0x76, counter])))
    }

    fn transfer_exit(&mut self, body: &[u8]) -> Result<Option<Response>, Nrc> {
        if !body.is_empty() {
            return Err(Nrc::IncorrectLength);
        }
        self.programming()?;
        match self.download {
            Download::Transferring { slot, size, done, .. } if done == size => {
                self.download = Download::Complete { slot, size };
                Ok(Some(Response::of(&[0x77])))
            }
            _ => Err(Nrc::RequestSequenceError),
        }
    }

    fn routine_control(&mut self, body: &[u8]) -> Result<Option<Response>, Nrc> {
        let [sub, hi, lo] = body else { return Err(Nrc::IncorrectLength) };
        if *sub != 1 {
            return Err(Nrc::SubFunctionNotSupported);
        }
        self.programming()?;
        match u16::from_be_bytes([*hi, *lo]) {
            routine::CHECK => {
                let (Download::Complete { slot, size } | Download::Checked { slot, size, .. }) = self.download else {
                    return Err(Nrc::RequestSequenceError);
                };
                let result = self.check(slot, size);
                let refused = match result {
                    CheckResult::Valid => None,
                    CheckResult::BadSignature => Some(UpdateResult::SignatureRefused),
                    CheckResult::BadBlob => Some(UpdateResult::BlobRefused),
                };
                if let Some(r) = refused {
                    self.update.record(r);
                    self.stats.failed_checks = self.stats.failed_checks.saturating_add(1);
                }
                self.download = Download::Checked { slot, size, result };
                let status = match result {
                    CheckResult::Valid => 0,
                    CheckResult::BadSignature => 1,
                    CheckResult::BadBlob => 2,
                };
                Ok(Some(Response::of(&[0x71, 1, *hi, *lo, status])))
            }
            routine::ACTIVATE => match self.download {
                Download::Checked { slot, size, result: CheckResult::Valid } => {
                    self.pending = Some((slot, size.saturating_sub(SIGNATURE_LEN)));
                    self.download = Download::None;
                    Ok(Some(Response::of(&[0x71, 1, *hi, *lo, 0])))
                }
                Download::Checked { .. } => Err(Nrc::ConditionsNotCorrect),
                _ => Err(Nrc::RequestSequenceError),
            },
            _ => Err(Nrc::RequestOutOfRange),
        }
    }

    /// The signature first (a forged blob is not parsed), then the blob.
    fn check(&self, slot: Slot, size: usize) -> CheckResult {
        let image = self.store.read(slot);
        let blob_len = size.saturating_sub(SIGNATURE_LEN);
        let (Some(blob), Some(sig)) = (image.get(..blob_len), image.get(blob_len..size)) else {
            return CheckResult::BadBlob;
        };
        let Ok(sig) = <&[u8; SIGNATURE_LEN]>::try_from(sig) else { return CheckResult::BadBlob };
        if !self.verifier.verify(blob, sig) {
            return CheckResult::BadSignature;
        }
        match crate::policy::Policy::<'_, N>::from_bytes(blob) {
            Ok(_) => CheckResult::Valid,
            Err(_) => CheckResult::BadBlob,
        }
    }
}

#[cfg(test)]
pub(crate) mod tests;
