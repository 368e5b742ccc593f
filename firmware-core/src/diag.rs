//! The ECU's diagnostic endpoint: [`crate::isotp`] reassembly in front of
//! the [`crate::uds`] server, one CAN frame in, at most two out (a flow
//! control, and a response that fits a single frame: every response of
//! this server does). The host `ecu` and the ECU image run this one.

use crate::isotp::{Frame, IsoTpConfig, Receiver, RxEvent, Sender, TxStep};
use crate::uds::{ImageVerifier, SlotStore, UdsServer};

/// The frames to send after one received frame, in order.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Replies {
    frames: [Option<Frame>; 2],
}

impl Replies {
    fn push(&mut self, frame: Frame) {
        if let Some(slot) = self.frames.iter_mut().find(|f| f.is_none()) {
            *slot = Some(frame);
        }
    }

    /// The frames, in sending order.
    pub fn iter(&self) -> impl Iterator<Item = &Frame> {
        self.frames.iter().flatten()
    }
}

impl IntoIterator for Replies {
    type Item = Frame;
    type IntoIter = core::iter::Flatten<core::array::IntoIter<Option<Frame>, 2>>;
    fn into_iter(self) -> Self::IntoIter {
        self.frames.into_iter().flatten()
    }
}

/// ISO-TP receiver (requests of up to `R` bytes) and UDS server (policy
/// scratch `N`).
#[derive(Debug)]
pub struct Endpoint<S, V, const N: usize, const R: usize> {
    cfg: IsoTpConfig,
    rx: Receiver<R>,
    /// The UDS server.
    pub server: UdsServer<S, V, N>,
    /// ISO-TP errors seen (a lost or repeated consecutive frame, a time-out).
    pub transport_errors: u32,
}

impl<S: SlotStore, V: ImageVerifier, const N: usize, const R: usize> Endpoint<S, V, N, R> {
    /// The endpoint with `cfg` (its block size and STmin answer a first
    /// frame) around `server`.
    pub fn new(cfg: IsoTpConfig, server: UdsServer<S, V, N>) -> Self {
        Self { cfg, rx: Receiver::new(cfg), server, transport_errors: 0 }
    }

    /// One received frame's data at `now_us`; `entropy` seeds a
    /// SecurityAccess seed. Returns the frames to send now.
    pub fn on_frame(&mut self, now_us: u64, data: &[u8], entropy: u32) -> Replies {
        let mut out = Replies::default();
        if self.rx.poll(now_us).is_some() {
            self.transport_failed();
        }
        // S3 runs from the previous request: a session silent too long ends
        // before this frame's request is taken.
        self.server.poll(now_us);
        let step = self.rx.on_frame(now_us, data);
        if let Some(fc) = step.send {
            out.push(fc);
        }
        match step.event {
            RxEvent::Complete => {
                if let Some(r) = self.server.handle(now_us, self.rx.message(), entropy) {
                    if let Ok(mut s) = Sender::new(self.cfg, r.data()) {
                        if let TxStep::Send(f) = s.poll(now_us) {
                            out.push(f);
                        }
                    }
                }
            }
            RxEvent::Failed(_) => self.transport_failed(),
            RxEvent::Ignored | RxEvent::InProgress => {}
        }
        self.server.poll(now_us);
        out
    }

    fn transport_failed(&mut self) {
        self.transport_errors = self.transport_errors.saturating_add(1);
        self.server.note_transport_failure();
    }

    /// Applies the time-outs at `now_us` without a frame (N_Cr, S3).
    pub fn poll(&mut self, now_us: u64) {
        if self.rx.poll(now_us).is_some() {
            self.transport_failed();
        }
        self.server.poll(now_us);
    }
}
