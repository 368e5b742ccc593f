//! ISO-TP (ISO 15765-2) transport over classic CAN and CAN FD: one message
//! of up to 4 GiB in single, first, consecutive and flow-control frames.
//!
//! | frame | byte 0 | then |
//! |---|---|---|
//! | single (SF) | `0L` (L = 1‥7) | the data |
//! | single, CAN FD escape | `00` | L (8‥62), the data |
//! | first (FF) | `1L LL` (12-bit length, 8‥4095) | the data |
//! | first, escape | `10 00` | 32-bit length, the data |
//! | consecutive (CF) | `2N` (N = sequence number, 1, 2, … 15, 0, 1, …) | the data |
//! | flow control (FC) | `3S` (S: 0 continue, 1 wait, 2 overflow) | block size, STmin |
//!
//! A [`Sender`] turns one message into frames, waiting for the receiver's
//! flow control after the first frame and after every block, and spacing
//! consecutive frames by its STmin; a [`Receiver`] reassembles into a buffer
//! whose capacity is in its type, answering a first frame with flow control
//! (or with overflow where the message cannot fit). Neither owns a bus or a
//! clock: frames go in and out as bytes, time as µs stamps from the caller,
//! so the ECU, the `ecu` process and the host's tester run the same code.
//! The transmit confirmations (N_As, N_Ar) belong to the CAN driver; the
//! endpoint keeps N_Bs (a sender waiting for flow control) and N_Cr (a
//! receiver waiting for the next consecutive frame).
//!
//! Errors end the message (the other side's frames are then ignored until
//! a new single or first frame), never panic.

use crate::ConfigError;

/// Data lengths a CAN FD frame can have past 8 bytes (ISO 11898-1 DLC 9‥15).
pub const FD_LENGTHS: [usize; 7] = [12, 16, 20, 24, 32, 48, 64];
/// The longest frame: a CAN FD frame's 64 bytes.
pub const MAX_FRAME: usize = 64;
/// ISO 15765-2's N_Bs and N_Cr time-outs: 1000 ms.
pub const DEFAULT_TIMEOUT_US: u32 = 1_000_000;
/// Flow-control WAIT frames a sender accepts in a row before it gives up
/// (ISO 15765-2's N_WFTmax; its value is the application's: 10 here, 10 s of
/// waiting at the default N_Bs).
pub const DEFAULT_MAX_WAITS: u8 = 10;
/// The padding byte of frames shorter than their length (the value AUTOSAR
/// CanTp and the Linux kernel's ISO-TP sockets use by default).
pub const DEFAULT_PADDING: u8 = 0xCC;
/// The longest message a first frame's 12-bit length carries.
const FF_DL_12BIT_MAX: u32 = 4095;

/// The minimum separation time between consecutive frames, as flow control
/// carries it: 0x00‥0x7F ms, 0xF1‥0xF9 100‥900 µs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StMin(pub u8);

impl StMin {
    /// The shortest encoding not shorter than `us` (saturating at 127 ms).
    #[must_use]
    pub fn from_us(us: u32) -> Self {
        match us {
            0 => Self(0),
            1..=900 => Self(0xF0_u8.saturating_add(u8::try_from(us.div_ceil(100)).unwrap_or(9).min(9))),
            _ => Self(u8::try_from(us.div_ceil(1000)).unwrap_or(0x7F).min(0x7F)),
        }
    }

    /// The separation in µs; a reserved value counts as 127 ms, as ISO
    /// 15765-2 tells a sender to.
    #[must_use]
    pub fn as_us(self) -> u32 {
        match self.0 {
            v @ 0x00..=0x7F => u32::from(v).saturating_mul(1000),
            v @ 0xF1..=0xF9 => u32::from(v & 0x0F).saturating_mul(100),
            _ => 127_000,
        }
    }
}

/// Flow-control status.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FlowStatus {
    /// Continue to send (CTS).
    Continue,
    /// Wait for another flow control.
    Wait,
    /// The message does not fit the receiver (OVFLW).
    Overflow,
}

/// One endpoint's settings.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct IsoTpConfig {
    /// Frame length sent (TX_DL): 8 on classic CAN, 8 or one of
    /// [`FD_LENGTHS`] on CAN FD.
    pub tx_dl: u8,
    /// Padding byte of short frames; `None`: classic frames as short as their
    /// content (CAN FD frames are always padded to a valid length).
    pub padding: Option<u8>,
    /// Block size the receiver asks for (0: no further flow control).
    pub block_size: u8,
    /// Separation the receiver asks for.
    pub st_min: StMin,
    /// N_Bs: a sender's wait for flow control, µs.
    pub n_bs_us: u32,
    /// N_Cr: a receiver's wait for a consecutive frame, µs.
    pub n_cr_us: u32,
    /// WAIT flow controls in a row a sender accepts.
    pub max_waits: u8,
}

impl IsoTpConfig {
    /// Classic CAN: 8-byte frames padded with 0xCC, block size 0, STmin 0,
    /// the standard time-outs.
    pub const CLASSIC: Self = Self {
        tx_dl: 8,
        padding: Some(DEFAULT_PADDING),
        block_size: 0,
        st_min: StMin(0),
        n_bs_us: DEFAULT_TIMEOUT_US,
        n_cr_us: DEFAULT_TIMEOUT_US,
        max_waits: DEFAULT_MAX_WAITS,
    };
    /// CAN FD with 64-byte frames, otherwise as [`IsoTpConfig::CLASSIC`].
    pub const FD64: Self = Self { tx_dl: 64, ..Self::CLASSIC };

    /// Checks the frame length and the time-outs.
    ///
    /// # Errors
    /// [`ConfigError`] naming the field.
    pub fn validate(&self) -> Result<(), ConfigError> {
        if self.tx_dl != 8 && !FD_LENGTHS.contains(&usize::from(self.tx_dl)) {
            return Err(ConfigError { field: "tx_dl", reason: "must be 8, 12, 16, 20, 24, 32, 48 or 64" });
        }
        if self.n_bs_us == 0 || self.n_cr_us == 0 {
            return Err(ConfigError { field: "n_bs_us/n_cr_us", reason: "must be positive" });
        }
        Ok(())
    }

    fn tx_dl(&self) -> usize {
        usize::from(self.tx_dl)
    }

    /// The longest single-frame message.
    fn sf_max(&self) -> usize {
        if self.tx_dl > 8 {
            self.tx_dl().saturating_sub(2)
        } else {
            7
        }
    }
}

/// Why a message failed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum IsoTpError {
    /// A frame too short for what its first byte says, or of a reserved type.
    #[error("ISO-TP: malformed frame (PCI 0x{pci:02X}, {len} bytes)")]
    Malformed {
        /// Its first byte.
        pci: u8,
        /// Its length.
        len: usize,
    },
    /// A consecutive frame out of sequence.
    #[error("ISO-TP: consecutive frame {got}, expected {expected}")]
    WrongSequence {
        /// The sequence number expected.
        expected: u8,
        /// The one received.
        got: u8,
    },
    /// The message does not fit the receiver's buffer.
    #[error("ISO-TP: a {len}-byte message does not fit {capacity} bytes")]
    Overflow {
        /// The first frame's length.
        len: u32,
        /// The buffer's.
        capacity: usize,
    },
    /// The receiver answered overflow.
    #[error("ISO-TP: the receiver has no room for the message")]
    ReceiverOverflow,
    /// More WAIT flow controls in a row than allowed.
    #[error("ISO-TP: {0} WAIT flow controls in a row")]
    TooManyWaits(u8),
    /// A flow control with a reserved status.
    #[error("ISO-TP: flow status {0} is reserved")]
    InvalidFlowStatus(u8),
    /// N_Bs expired: no flow control came.
    #[error("ISO-TP: no flow control within N_Bs")]
    FlowControlTimeout,
    /// N_Cr expired: no consecutive frame came.
    #[error("ISO-TP: no consecutive frame within N_Cr")]
    ConsecutiveTimeout,
    /// A message of no bytes, or over 4 GiB.
    #[error("ISO-TP: a message must have 1 to 2^32-1 bytes")]
    Length,
}

/// One frame to send: its bytes.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct Frame {
    bytes: [u8; MAX_FRAME],
    len: u8,
}

impl core::fmt::Debug for Frame {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "Frame({:02X?})", self.data())
    }
}

impl Frame {
    /// Its data bytes.
    #[must_use]
    pub fn data(&self) -> &[u8] {
        self.bytes.get(..usize::from(self.len)).unwrap_or(&[])
    }

    /// A frame of `head` then `body`, padded as `cfg` says.
    fn build(cfg: &IsoTpConfig, head: &[u8], body: &[u8]) -> Self {
        let mut bytes = [cfg.padding.unwrap_or(DEFAULT_PADDING); MAX_FRAME];
        let n = copy(&mut bytes, head);
        let n = n.saturating_add(copy(bytes.get_mut(n..).unwrap_or(&mut []), body));
        let len = match cfg.padding {
            Some(_) if n <= 8 => 8,
            None if n <= 8 => n,
            _ => FD_LENGTHS.iter().copied().find(|&l| l >= n).unwrap_or(MAX_FRAME),
        };
        Self { bytes, len: u8::try_from(len).unwrap_or(64) }
    }

    /// A flow control frame.
    fn flow_control(cfg: &IsoTpConfig, status: FlowStatus) -> Self {
        let s = match status {
            FlowStatus::Continue => 0,
            FlowStatus::Wait => 1,
            FlowStatus::Overflow => 2,
        };
        // Flow control always goes in a classic-length frame.
        let cfg = IsoTpConfig { tx_dl: 8, ..*cfg };
        Self::build(&cfg, &[0x30 | s, cfg.block_size, cfg.st_min.0], &[])
    }
}

/// Copies what fits; returns the bytes copied.
fn copy(dst: &mut [u8], src: &[u8]) -> usize {
    let mut n = 0_usize;
    for (d, s) in dst.iter_mut().zip(src) {
        *d = *s;
        n = n.saturating_add(1);
    }
    n
}

/// A frame's protocol control information.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Pci<'a> {
    /// A whole message.
    Single(&'a [u8]),
    /// The first bytes of a message of `len` bytes.
    First {
        /// The message's length.
        len: u32,
        /// Its first bytes.
        data: &'a [u8],
    },
    /// Further bytes (the sequence number's low 4 bits).
    Consecutive {
        /// Sequence number.
        sn: u8,
        /// The bytes (with any padding: the receiver knows how many count).
        data: &'a [u8],
    },
    /// Flow control.
    FlowControl {
        /// Status (its raw nibble where reserved).
        status: Result<FlowStatus, u8>,
        /// Block size.
        block_size: u8,
        /// Separation.
        st_min: StMin,
    },
}

impl<'a> Pci<'a> {
    /// Parses a frame's data.
    ///
    /// # Errors
    /// [`IsoTpError::Malformed`]: too short, a length of 0 or beyond the
    /// frame, or a reserved frame type.
    pub fn parse(frame: &'a [u8]) -> Result<Self, IsoTpError> {
        let bad = IsoTpError::Malformed { pci: frame.first().copied().unwrap_or(0), len: frame.len() };
        let (&b0, rest) = frame.split_first().ok_or(bad)?;
        match b0 >> 4 {
            0 => {
                let (len, data) = match (b0 & 0x0F, rest.split_first()) {
                    // The CAN FD escape: length in byte 1, only past 8 bytes.
                    (0, Some((&l, d))) if frame.len() > 8 && l > 0 => (usize::from(l), d),
                    (0, _) => return Err(bad),
                    (l, _) if l <= 7 => (usize::from(l), rest),
                    _ => return Err(bad),
                };
                data.get(..len).map(Pci::Single).ok_or(bad)
            }
            1 => {
                let short = u32::from(b0 & 0x0F) << 8 | u32::from(*rest.first().ok_or(bad)?);
                let (len, data) = if short == 0 {
                    let Some(&[b0, b1, b2, b3]) = rest.get(1..5) else { return Err(bad) };
                    let len = u32::from_be_bytes([b0, b1, b2, b3]);
                    // The escape is for lengths the 12 bits cannot carry.
                    if len <= FF_DL_12BIT_MAX {
                        return Err(bad);
                    }
                    (len, rest.get(5..).ok_or(bad)?)
                } else {
                    (short, rest.get(1..).ok_or(bad)?)
                };
                // A first frame is a whole frame of at least 8 bytes and
                // starts a message no single frame of its length carries.
                let sf_max = if frame.len() > 8 { frame.len().saturating_sub(2) } else { 7 };
                if frame.len() < 8 || usize::try_from(len).is_ok_and(|l| l <= sf_max) {
                    return Err(bad);
                }
                Ok(Pci::First { len, data })
            }
            2 => Ok(Pci::Consecutive { sn: b0 & 0x0F, data: rest }),
            3 => {
                let status = match b0 & 0x0F {
                    0 => Ok(FlowStatus::Continue),
                    1 => Ok(FlowStatus::Wait),
                    2 => Ok(FlowStatus::Overflow),
                    s => Err(s),
                };
                let block_size = *rest.first().ok_or(bad)?;
                let st_min = StMin(*rest.get(1).ok_or(bad)?);
                Ok(Pci::FlowControl { status, block_size, st_min })
            }
            _ => Err(bad),
        }
    }
}

/// What a sender does next.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TxStep {
    /// Send this frame now.
    Send(Frame),
    /// Wait for a flow control (until the µs stamp, N_Bs).
    AwaitFlowControl {
        /// When N_Bs expires.
        until_us: u64,
    },
    /// Wait for STmin (until the µs stamp).
    Sleep {
        /// When the next frame may go.
        until_us: u64,
    },
    /// The whole message is sent.
    Done,
    /// The message failed.
    Failed(IsoTpError),
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum TxState {
    Start,
    AwaitFc { until_us: u64 },
    Sending { next_us: u64, block_left: Option<u8> },
    Done,
    Failed(IsoTpError),
}

/// Sends one message.
#[derive(Clone, Debug)]
pub struct Sender<'a> {
    cfg: IsoTpConfig,
    msg: &'a [u8],
    sent: usize,
    sn: u8,
    st_min_us: u32,
    block_size: u8,
    waits: u8,
    state: TxState,
    /// A frame was returned and not yet confirmed.
    unconfirmed: bool,
}

impl<'a> Sender<'a> {
    /// A sender of `msg`.
    ///
    /// # Errors
    /// [`IsoTpError::Length`] for an empty message or one over 2³²−1 bytes.
    pub fn new(cfg: IsoTpConfig, msg: &'a [u8]) -> Result<Self, IsoTpError> {
        if msg.is_empty() || u32::try_from(msg.len()).is_err() {
            return Err(IsoTpError::Length);
        }
        Ok(Self {
            cfg,
            msg,
            sent: 0,
            sn: 1,
            st_min_us: 0,
            block_size: 0,
            waits: 0,
            state: TxState::Start,
            unconfirmed: false,
        })
    }

    /// The frame [`poll`](Self::poll) last returned left at `now_us` (ISO
    /// 15765-2's L_Data.confirm). STmin and N_Bs run from here rather than
    /// from the poll, so a sender descheduled between the poll and the
    /// write still keeps STmin on the wire; without a confirmation they run
    /// from the poll.
    pub fn confirm(&mut self, now_us: u64) {
        if !core::mem::take(&mut self.unconfirmed) {
            return;
        }
        self.state = match self.state {
            TxState::Sending { next_us, block_left } => {
                let sent_at = now_us.saturating_add(u64::from(self.st_min_us));
                TxState::Sending { next_us: next_us.max(sent_at), block_left }
            }
            TxState::AwaitFc { until_us } => {
                TxState::AwaitFc { until_us: until_us.max(now_us.saturating_add(u64::from(self.cfg.n_bs_us))) }
            }
            other => other,
        };
    }

    /// The next step at time `now_us`.
    pub fn poll(&mut self, now_us: u64) -> TxStep {
        let step = self.step(now_us);
        self.unconfirmed = matches!(step, TxStep::Send(_));
        step
    }

    fn step(&mut self, now_us: u64) -> TxStep {
        match self.state {
            TxState::Start => {
                let len = self.msg.len();
                if len <= self.cfg.sf_max() {
                    self.state = TxState::Done;
                    let f = if len <= 7 {
                        Frame::build(&self.cfg, &[len as u8], self.msg)
                    } else {
                        Frame::build(&self.cfg, &[0x00, len as u8], self.msg)
                    };
                    return TxStep::Send(f);
                }
                let len32 = u32::try_from(len).unwrap_or(u32::MAX);
                let head: &[u8] = if len32 <= FF_DL_12BIT_MAX {
                    &[0x10 | (len32 >> 8) as u8, len32 as u8]
                } else {
                    let [b0, b1, b2, b3] = len32.to_be_bytes();
                    &[0x10, 0x00, b0, b1, b2, b3]
                };
                let n = self.cfg.tx_dl().saturating_sub(head.len());
                let f = Frame::build(&self.cfg, head, self.msg.get(..n).unwrap_or(self.msg));
                self.sent = n;
                self.state = TxState::AwaitFc { until_us: now_us.saturating_add(u64::from(self.cfg.n_bs_us)) };
                TxStep::Send(f)
            }
            TxState::AwaitFc { until_us } if now_us > until_us => self.fail(IsoTpError::FlowControlTimeout),
            TxState::AwaitFc { until_us } => TxStep::AwaitFlowControl { until_us },
            TxState::Sending { next_us, .. } if now_us < next_us => TxStep::Sleep { until_us: next_us },
            TxState::Sending { block_left, .. } => {
                let n = self.cfg.tx_dl().saturating_sub(1);
                let rest = self.msg.get(self.sent..).unwrap_or(&[]);
                let chunk = rest.get(..n).unwrap_or(rest);
                let f = Frame::build(&self.cfg, &[0x20 | self.sn], chunk);
                self.sent = self.sent.saturating_add(chunk.len());
                self.sn = self.sn.wrapping_add(1) & 0x0F;
                let next_us = now_us.saturating_add(u64::from(self.st_min_us));
                self.state = match block_left.map(|b| b.saturating_sub(1)) {
                    _ if self.sent >= self.msg.len() => TxState::Done,
                    Some(0) => TxState::AwaitFc { until_us: now_us.saturating_add(u64::from(self.cfg.n_bs_us)) },
                    left => TxState::Sending { next_us, block_left: left },
                };
                TxStep::Send(f)
            }
            TxState::Done => TxStep::Done,
            TxState::Failed(e) => TxStep::Failed(e),
        }
    }

    /// Takes a flow control frame received at `now_us`; one that comes when
    /// none is awaited is ignored, as ISO 15765-2 says.
    ///
    /// # Errors
    /// The message fails: a malformed frame, overflow, a reserved status,
    /// too many WAITs.
    pub fn on_flow_control(&mut self, now_us: u64, frame: &[u8]) -> Result<(), IsoTpError> {
        let TxState::AwaitFc { .. } = self.state else { return Ok(()) };
        self.unconfirmed = false;
        let Pci::FlowControl { status, block_size, st_min } = Pci::parse(frame)? else { return Ok(()) };
        match status {
            Ok(FlowStatus::Continue) => {
                self.waits = 0;
                self.block_size = block_size;
                self.st_min_us = st_min.as_us();
                let block_left = (block_size > 0).then_some(block_size);
                self.state = TxState::Sending { next_us: now_us, block_left };
                Ok(())
            }
            Ok(FlowStatus::Wait) => {
                self.waits = self.waits.saturating_add(1);
                if self.waits > self.cfg.max_waits {
                    let TxStep::Failed(e) = self.fail(IsoTpError::TooManyWaits(self.waits)) else { return Ok(()) };
                    return Err(e);
                }
                self.state = TxState::AwaitFc { until_us: now_us.saturating_add(u64::from(self.cfg.n_bs_us)) };
                Ok(())
            }
            Ok(FlowStatus::Overflow) => {
                self.state = TxState::Failed(IsoTpError::ReceiverOverflow);
                Err(IsoTpError::ReceiverOverflow)
            }
            Err(s) => {
                self.state = TxState::Failed(IsoTpError::InvalidFlowStatus(s));
                Err(IsoTpError::InvalidFlowStatus(s))
            }
        }
    }

    /// Bytes sent so far.
    #[must_use]
    pub fn sent(&self) -> usize {
        self.sent
    }

    fn fail(&mut self, e: IsoTpError) -> TxStep {
        self.state = TxState::Failed(e);
        TxStep::Failed(e)
    }
}

/// What a received frame did.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RxEvent {
    /// Nothing for the receiver (a flow control, a stray consecutive frame).
    Ignored,
    /// Part of a message.
    InProgress,
    /// A whole message: [`Receiver::message`].
    Complete,
    /// The message being received failed.
    Failed(IsoTpError),
}

/// A received frame's result: the event and a flow control to send.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RxStep {
    /// What happened.
    pub event: RxEvent,
    /// A flow control frame to send now.
    pub send: Option<Frame>,
    /// A new single or first frame ended a message being received (ISO
    /// 15765-2's N_UNEXP_PDU): that one is lost, this one goes on.
    pub interrupted: bool,
}

impl RxStep {
    const IGNORED: Self = Self::of(RxEvent::Ignored, None);

    const fn of(event: RxEvent, send: Option<Frame>) -> Self {
        Self { event, send, interrupted: false }
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum RxState {
    Idle,
    Receiving { len: usize, frame_len: usize, sn: u8, block_left: Option<u8>, until_us: u64 },
    Complete { len: usize },
}

/// Reassembles messages of up to `N` bytes.
#[derive(Clone, Debug)]
pub struct Receiver<const N: usize> {
    cfg: IsoTpConfig,
    buf: [u8; N],
    got: usize,
    state: RxState,
}

impl<const N: usize> Receiver<N> {
    /// A receiver answering with `cfg`'s block size and STmin.
    #[must_use]
    pub fn new(cfg: IsoTpConfig) -> Self {
        Self { cfg, buf: [0; N], got: 0, state: RxState::Idle }
    }

    /// The last complete message (empty while none is).
    #[must_use]
    pub fn message(&self) -> &[u8] {
        match self.state {
            RxState::Complete { len } => self.buf.get(..len).unwrap_or(&[]),
            _ => &[],
        }
    }

    /// Whether a message is being received.
    #[must_use]
    pub fn busy(&self) -> bool {
        matches!(self.state, RxState::Receiving { .. })
    }

    /// Checks N_Cr at `now_us`: a message waiting too long for its next
    /// consecutive frame fails.
    pub fn poll(&mut self, now_us: u64) -> Option<IsoTpError> {
        match self.state {
            RxState::Receiving { until_us, .. } if now_us > until_us => {
                self.state = RxState::Idle;
                Some(IsoTpError::ConsecutiveTimeout)
            }
            _ => None,
        }
    }

    /// Takes one frame's data received at `now_us`.
    pub fn on_frame(&mut self, now_us: u64, frame: &[u8]) -> RxStep {
        let pci = match Pci::parse(frame) {
            Ok(p) => p,
            // A malformed frame ends nothing: ISO 15765-2 ignores it.
            Err(e) => return RxStep::of(RxEvent::Failed(e), None),
        };
        let was_busy = self.busy();
        let step = match pci {
            Pci::Single(data) => {
                if data.len() > N {
                    self.state = RxState::Idle;
                    return Self::failed(IsoTpError::Overflow { len: data.len() as u32, capacity: N });
                }
                self.got = copy(&mut self.buf, data);
                self.state = RxState::Complete { len: data.len() };
                RxStep::of(RxEvent::Complete, None)
            }
            Pci::First { len, data } => {
                let Ok(total) = usize::try_from(len) else {
                    return Self::failed(IsoTpError::Overflow { len, capacity: N });
                };
                if total > N {
                    self.state = RxState::Idle;
                    return RxStep::of(
                        RxEvent::Failed(IsoTpError::Overflow { len, capacity: N }),
                        Some(Frame::flow_control(&self.cfg, FlowStatus::Overflow)),
                    );
                }
                self.got = copy(&mut self.buf, data);
                let block_left = (self.cfg.block_size > 0).then_some(self.cfg.block_size);
                let until_us = now_us.saturating_add(u64::from(self.cfg.n_cr_us));
                self.state = RxState::Receiving { len: total, frame_len: frame.len(), sn: 1, block_left, until_us };
                RxStep::of(RxEvent::InProgress, Some(Frame::flow_control(&self.cfg, FlowStatus::Continue)))
            }
            Pci::Consecutive { sn, data } => return self.consecutive(now_us, sn, data, frame.len()),
            Pci::FlowControl { .. } => return RxStep::IGNORED,
        };
        RxStep { interrupted: was_busy, ..step }
    }

    fn consecutive(&mut self, now_us: u64, sn: u8, data: &[u8], frame_len: usize) -> RxStep {
        let RxState::Receiving { len, frame_len: rx_dl, sn: want, block_left, .. } = self.state else {
            return RxStep::IGNORED;
        };
        if sn != want {
            self.state = RxState::Idle;
            return Self::failed(IsoTpError::WrongSequence { expected: want, got: sn });
        }
        let need = len.saturating_sub(self.got).min(rx_dl.saturating_sub(1));
        // Every consecutive frame but the last is as long as the first frame.
        let last = need < rx_dl.saturating_sub(1) || len.saturating_sub(self.got) == need;
        if data.len() < need || (!last && frame_len != rx_dl) {
            self.state = RxState::Idle;
            return Self::failed(IsoTpError::Malformed { pci: 0x20 | sn, len: frame_len });
        }
        let dst = self.buf.get_mut(self.got..).unwrap_or(&mut []);
        self.got = self.got.saturating_add(copy(dst, data.get(..need).unwrap_or(data)));
        if self.got >= len {
            self.state = RxState::Complete { len };
            return RxStep::of(RxEvent::Complete, None);
        }
        let until_us = now_us.saturating_add(u64::from(self.cfg.n_cr_us));
        let sn = want.wrapping_add(1) & 0x0F;
        let (block_left, send) = match block_left.map(|b| b.saturating_sub(1)) {
            Some(0) => (Some(self.cfg.block_size), Some(Frame::flow_control(&self.cfg, FlowStatus::Continue))),
            left => (left, None),
        };
        self.state = RxState::Receiving { len, frame_len: rx_dl, sn, block_left, until_us };
        RxStep::of(RxEvent::InProgress, send)
    }

    fn failed(e: IsoTpError) -> RxStep {
        RxStep::of(RxEvent::Failed(e), None)
    }
}

#[cfg(test)]
mod tests;
