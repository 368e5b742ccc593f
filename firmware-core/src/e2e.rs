//! End-to-end protection after **AUTOSAR E2E Profile 2** (AUTOSAR E2E
//! Protocol Specification, "Specification of E2E Profile 2").
//!
//! Why Profile 2 and not Profile 1: Profile 2 folds a per-message,
//! per-counter **DataID** (one byte out of a 16-entry list, chosen by the
//! alive counter) into the CRC. A frame that arrives under the wrong CAN
//! identifier (masquerade, a mis-routed gateway) therefore fails the CRC.
//! Its CRC-8H2F (0x2F; 0x97 in Koopman's notation) keeps Hamming distance 4
//! for up to 119 data bits, which covers a classic frame's 7 data bytes plus
//! the DataID, and having an even number of terms it detects every error of
//! odd weight.
//!
//! Layout (Profile 2): byte 0 is the CRC; the low nibble of byte 1 is the
//! 4-bit alive counter (0‥15, wrapping); the high nibble of byte 1 and the
//! remaining bytes are application data.
//!
//! CRC = CRC-8H2F over bytes 1‥len−1, then over `DataIDList[counter]`
//! (`Crc_CalculateCRC8H2F` called twice, the second time with
//! `IsFirstCall = FALSE`).
//!
//! On payloads longer than 8 bytes (the CAN FD frames) a CRC-8 gives only a
//! 2⁻⁸ residual probability per corrupted frame and no guaranteed Hamming
//! distance above 2 bits; single-bit and odd-weight errors are still always
//! detected. AUTOSAR would use Profile 5/6 (CRC-16) there; this is recorded in
//! `docs/frames.md`.

use crate::crc::Crc8H2f;

/// Number of alive counter values (4-bit counter).
pub const COUNTER_MODULO: u8 = 16;
/// Mask of the counter bits in byte 1.
pub const COUNTER_MASK: u8 = 0x0F;

/// The 16 DataIDs of one message, indexed by the alive counter.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct DataIdList(pub [u8; 16]);

impl DataIdList {
    /// The list `base, base+1, …, base+15` (wrapping), the convention hugdrl's
    /// frames use (bases in [`crate::wire`]).
    #[must_use]
    // `i < 16` bounds both the index and the increment.
    #[allow(clippy::indexing_slicing, clippy::arithmetic_side_effects)]
    pub const fn sequential(base: u8) -> Self {
        let mut ids = [0_u8; 16];
        let mut i = 0_u8;
        while i < 16 {
            ids[i as usize] = base.wrapping_add(i);
            i += 1;
        }
        Self(ids)
    }

    /// The DataID used with alive counter `counter` (only its low 4 bits count).
    #[must_use]
    pub fn for_counter(&self, counter: u8) -> u8 {
        self.0.get(usize::from(counter & COUNTER_MASK)).copied().unwrap_or(0)
    }
}

/// Why a frame failed the E2E check.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum E2eError {
    /// The payload does not have the configured length.
    #[error("E2E: payload is {found} bytes, expected {expected}")]
    WrongLength {
        /// Configured length in bytes.
        expected: usize,
        /// Received length in bytes.
        found: usize,
    },
    /// The CRC byte does not match the payload and DataID.
    #[error("E2E: CRC 0x{received:02X} received, 0x{computed:02X} computed")]
    WrongCrc {
        /// CRC byte in the frame (byte 0).
        received: u8,
        /// CRC computed over the frame and its DataID.
        computed: u8,
    },
}

/// Computes the Profile 2 CRC of a payload (byte 0 is ignored).
///
/// Returns `None` for a payload shorter than 2 bytes.
#[must_use]
pub fn compute_crc(data: &[u8], ids: &DataIdList) -> Option<u8> {
    let body = data.get(1..)?;
    let counter = body.first()? & COUNTER_MASK;
    Some(Crc8H2f::new().update(body).update(&[ids.for_counter(counter)]).finish())
}

/// Sender side of Profile 2: writes the alive counter and the CRC.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Protector {
    ids: DataIdList,
    counter: u8,
}

impl Protector {
    /// A protector whose first frame carries counter 0.
    #[must_use]
    pub const fn new(ids: DataIdList) -> Self {
        Self { ids, counter: 0 }
    }

    /// The counter the next protected frame will carry.
    #[must_use]
    pub const fn next_counter(&self) -> u8 {
        self.counter
    }

    /// Sets the counter the next frame will carry (low 4 bits).
    pub fn set_next_counter(&mut self, counter: u8) {
        self.counter = counter & COUNTER_MASK;
    }

    /// Writes the counter into the low nibble of byte 1 (keeping the high
    /// nibble), the CRC into byte 0, and advances the counter.
    ///
    /// # Errors
    /// [`E2eError::WrongLength`] if `data` is shorter than 2 bytes; nothing is
    /// written then.
    pub fn protect(&mut self, data: &mut [u8]) -> Result<u8, E2eError> {
        let used = self.counter;
        protect_with_counter(data, &self.ids, used)?;
        self.counter = used.wrapping_add(1) & COUNTER_MASK;
        Ok(used)
    }
}

/// Writes `counter` and the CRC into `data` (stateless form of
/// [`Protector::protect`]).
///
/// # Errors
/// [`E2eError::WrongLength`] if `data` is shorter than 2 bytes.
pub fn protect_with_counter(data: &mut [u8], ids: &DataIdList, counter: u8) -> Result<(), E2eError> {
    let found = data.len();
    let short = E2eError::WrongLength { expected: 2, found };
    {
        let b1 = data.get_mut(1).ok_or(short)?;
        *b1 = (*b1 & !COUNTER_MASK) | (counter & COUNTER_MASK);
    }
    let crc = compute_crc(data, ids).ok_or(short)?;
    *data.first_mut().ok_or(short)? = crc;
    Ok(())
}

/// Checks length and CRC of one payload, statelessly; returns its counter.
///
/// # Errors
/// [`E2eError`] naming the failed check.
pub fn verify(data: &[u8], ids: &DataIdList, expected_len: usize) -> Result<u8, E2eError> {
    if data.len() != expected_len || expected_len < 2 {
        return Err(E2eError::WrongLength { expected: expected_len, found: data.len() });
    }
    let computed = compute_crc(data, ids).ok_or(E2eError::WrongLength { expected: expected_len, found: data.len() })?;
    let received = data.first().copied().unwrap_or(0);
    if received != computed {
        return Err(E2eError::WrongCrc { received, computed });
    }
    Ok(data.get(1).copied().unwrap_or(0) & COUNTER_MASK)
}

/// Receiver configuration (Profile 2 check parameters).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ReceiverConfig {
    /// DataID list of the message.
    pub ids: DataIdList,
    /// Payload length in bytes (Profile 2 protects fixed-length data).
    pub length: usize,
    /// Largest accepted counter step (`MaxDeltaCounterInit`); a step of
    /// 2‥=this is "OK, some lost". 1‥=15; 0 is treated as 1.
    pub max_delta_counter: u8,
    /// Consecutive check cycles without usable data after which the receiver
    /// reports [`E2eStatus::Timeout`] and re-initialises
    /// (`MaxNoNewOrRepeatedData`, in cycles of the checking task).
    pub timeout_cycles: u16,
}

/// Result of one receiver check cycle.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum E2eStatus {
    /// CRC correct, counter advanced by exactly 1: data usable.
    Ok,
    /// CRC correct, counter advanced by 2‥=`max_delta_counter`: data usable,
    /// `lost` frames were lost.
    OkSomeLost {
        /// Frames missing between this one and the previous one.
        lost: u8,
    },
    /// CRC correct, first frame after start or time-out: not usable yet; the
    /// next in-sequence frame is.
    Initial,
    /// CRC correct, counter equal to the last one: not usable (stale data).
    Repeated,
    /// CRC correct, counter jumped by more than `max_delta_counter`: not usable;
    /// the receiver re-synchronises on it, so the next in-sequence frame is.
    WrongSequence {
        /// Counter step seen (mod 16).
        delta: u8,
    },
    /// No frame in this check cycle.
    NoNewData,
    /// Frame failed length or CRC: not usable.
    Error(E2eError),
    /// More than `timeout_cycles` consecutive cycles without usable data. The
    /// receiver re-initialises: the next valid frame is [`E2eStatus::Initial`].
    Timeout,
}

impl E2eStatus {
    /// Whether the frame checked in this cycle may be used by the application.
    #[must_use]
    pub const fn is_usable(self) -> bool {
        matches!(self, Self::Ok | Self::OkSomeLost { .. })
    }
}

/// Counts of each check outcome since the receiver was made (wrapping `u32`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct E2eStats {
    /// Usable frames.
    pub ok: u32,
    /// Frames inferred lost from counter steps > 1 (usable or not).
    pub lost: u32,
    /// Repeated counters.
    pub repeated: u32,
    /// Counter jumps beyond the accepted step.
    pub wrong_sequence: u32,
    /// CRC failures.
    pub wrong_crc: u32,
    /// Length failures.
    pub wrong_length: u32,
    /// Cycles without a frame.
    pub no_new_data: u32,
    /// Time-outs entered.
    pub timeouts: u32,
}

/// Profile 2 receiver state machine.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Receiver {
    config: ReceiverConfig,
    last_counter: Option<u8>,
    bad_cycles: u16,
    timed_out: bool,
    stats: E2eStats,
}

impl Receiver {
    /// A receiver waiting for its first frame.
    #[must_use]
    pub const fn new(config: ReceiverConfig) -> Self {
        Self {
            config,
            last_counter: None,
            bad_cycles: 0,
            timed_out: false,
            stats: E2eStats {
                ok: 0,
                lost: 0,
                repeated: 0,
                wrong_sequence: 0,
                wrong_crc: 0,
                wrong_length: 0,
                no_new_data: 0,
                timeouts: 0,
            },
        }
    }

    /// The configuration.
    #[must_use]
    pub const fn config(&self) -> &ReceiverConfig {
        &self.config
    }

    /// Outcome counts.
    #[must_use]
    pub const fn stats(&self) -> &E2eStats {
        &self.stats
    }

    /// The counter of the last accepted frame, if synchronised.
    #[must_use]
    pub const fn last_counter(&self) -> Option<u8> {
        self.last_counter
    }

    /// Forgets the sequence: the next valid frame is [`E2eStatus::Initial`].
    pub fn reset(&mut self) {
        self.last_counter = None;
        self.bad_cycles = 0;
        self.timed_out = false;
    }

    /// One check cycle: `Some(payload)` for a received frame, `None` for a
    /// cycle in which none arrived.
    pub fn check(&mut self, frame: Option<&[u8]>) -> E2eStatus {
        let status = match frame {
            None => {
                self.stats.no_new_data = self.stats.no_new_data.wrapping_add(1);
                E2eStatus::NoNewData
            }
            Some(data) => self.check_frame(data),
        };
        if status.is_usable() {
            self.bad_cycles = 0;
            self.timed_out = false;
            self.stats.ok = self.stats.ok.wrapping_add(1);
            return status;
        }
        if matches!(status, E2eStatus::Initial | E2eStatus::WrongSequence { .. }) {
            // A valid frame restarted the sequence: not a silent cycle.
            self.timed_out = false;
            self.bad_cycles = 0;
            return status;
        }
        self.bad_cycles = self.bad_cycles.saturating_add(1);
        if self.timed_out {
            return if matches!(status, E2eStatus::NoNewData) { E2eStatus::Timeout } else { status };
        }
        if self.bad_cycles > self.config.timeout_cycles {
            self.timed_out = true;
            self.last_counter = None;
            self.stats.timeouts = self.stats.timeouts.wrapping_add(1);
            return E2eStatus::Timeout;
        }
        status
    }

    fn check_frame(&mut self, data: &[u8]) -> E2eStatus {
        let counter = match verify(data, &self.config.ids, self.config.length) {
            Ok(c) => c,
            Err(e) => {
                match e {
                    E2eError::WrongCrc { .. } => {
                        self.stats.wrong_crc = self.stats.wrong_crc.wrapping_add(1);
                    }
                    E2eError::WrongLength { .. } => {
                        self.stats.wrong_length = self.stats.wrong_length.wrapping_add(1);
                    }
                }
                return E2eStatus::Error(e);
            }
        };
        let Some(last) = self.last_counter else {
            self.last_counter = Some(counter);
            return E2eStatus::Initial;
        };
        let delta = counter.wrapping_sub(last) & COUNTER_MASK;
        let max_delta = self.config.max_delta_counter.clamp(1, COUNTER_MODULO - 1);
        if delta == 0 {
            self.stats.repeated = self.stats.repeated.wrapping_add(1);
            return E2eStatus::Repeated;
        }
        self.last_counter = Some(counter);
        let lost = delta.saturating_sub(1);
        self.stats.lost = self.stats.lost.wrapping_add(u32::from(lost));
        if delta > max_delta {
            self.stats.wrong_sequence = self.stats.wrong_sequence.wrapping_add(1);
            E2eStatus::WrongSequence { delta }
        } else if lost == 0 {
            E2eStatus::Ok
        } else {
            E2eStatus::OkSomeLost { lost }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const IDS: DataIdList = DataIdList::sequential(0x10);

    fn config() -> ReceiverConfig {
        ReceiverConfig { ids: IDS, length: 8, max_delta_counter: 3, timeout_cycles: 4 }
    }

    fn frame(p: &mut Protector, payload: [u8; 6]) -> [u8; 8] {
        let mut f = [0_u8; 8];
        f[1] = 0x50;
        f[2..].copy_from_slice(&payload);
        p.protect(&mut f).unwrap();
        f
    }

    #[test]
    fn protect_then_verify() {
        let mut p = Protector::new(IDS);
        for k in 0..40_u8 {
            let f = frame(&mut p, [k, 1, 2, 3, 4, 5]);
            assert_eq!(verify(&f, &IDS, 8), Ok(k % 16));
            assert_eq!(f[1] & 0xF0, 0x50, "high nibble kept");
        }
    }

    #[test]
    fn crc_covers_data_id() {
        let mut p = Protector::new(IDS);
        let f = frame(&mut p, [9, 9, 9, 9, 9, 9]);
        let other = DataIdList::sequential(0x20);
        assert!(matches!(verify(&f, &other, 8), Err(E2eError::WrongCrc { .. })));
    }

    #[test]
    fn every_single_bit_flip_is_rejected() {
        let mut p = Protector::new(IDS);
        for k in 0..16_u8 {
            let f = frame(&mut p, [k, 0xA5, 0x5A, 0xFF, 0x00, k.wrapping_mul(17)]);
            for bit in 0..64 {
                let mut g = f;
                g[bit / 8] ^= 1 << (bit % 8);
                assert!(verify(&g, &IDS, 8).is_err(), "flip of bit {bit} in frame {k} passed");
            }
        }
    }

    /// The same for every hugdrl message at its own length (8, 16, 64 bytes)
    /// and DataIDs, through the receiver: a flipped frame is never usable.
    #[test]
    fn every_single_bit_flip_is_rejected_for_every_message() {
        for spec in crate::wire::MESSAGES {
            let mut p = Protector::new(spec.data_ids);
            for k in 0..16_u8 {
                let mut f = [0_u8; 64];
                let f = &mut f[..spec.len];
                for (i, b) in f.iter_mut().enumerate().skip(2) {
                    *b = (i as u8).wrapping_mul(31) ^ k;
                }
                p.protect(f).unwrap();
                for bit in 0..spec.len * 8 {
                    let mut rx = Receiver::new(spec.receiver_config());
                    let mut g = [0_u8; 64];
                    let g = &mut g[..spec.len];
                    g.copy_from_slice(f);
                    g[bit / 8] ^= 1 << (bit % 8);
                    assert!(
                        matches!(rx.check(Some(g)), E2eStatus::Error(E2eError::WrongCrc { .. })),
                        "{}: flip of bit {bit} passed",
                        spec.message
                    );
                }
            }
        }
    }

    #[test]
    fn receiver_sequence_states() {
        let mut p = Protector::new(IDS);
        let mut rx = Receiver::new(config());
        assert_eq!(rx.check(Some(&frame(&mut p, [0; 6]))), E2eStatus::Initial);
        assert_eq!(rx.check(Some(&frame(&mut p, [0; 6]))), E2eStatus::Ok);
        // Repeat the same counter.
        let f = frame(&mut p, [1; 6]);
        assert_eq!(rx.check(Some(&f)), E2eStatus::Ok);
        assert_eq!(rx.check(Some(&f)), E2eStatus::Repeated);
        // Lose two frames: delta 3 is accepted with max_delta_counter = 3.
        let _ = frame(&mut p, [0; 6]);
        let _ = frame(&mut p, [0; 6]);
        assert_eq!(rx.check(Some(&frame(&mut p, [0; 6]))), E2eStatus::OkSomeLost { lost: 2 });
        // Lose four: delta 5 is a wrong sequence, then re-synchronised.
        for _ in 0..4 {
            let _ = frame(&mut p, [0; 6]);
        }
        assert_eq!(rx.check(Some(&frame(&mut p, [0; 6]))), E2eStatus::WrongSequence { delta: 5 });
        assert_eq!(rx.check(Some(&frame(&mut p, [0; 6]))), E2eStatus::Ok);
        // Counter wraps 15 → 0 without complaint.
        for _ in 0..40 {
            assert_eq!(rx.check(Some(&frame(&mut p, [0; 6]))), E2eStatus::Ok);
        }
        let mut bad = frame(&mut p, [0; 6]);
        bad[5] ^= 0x10;
        assert!(matches!(rx.check(Some(&bad)), E2eStatus::Error(E2eError::WrongCrc { .. })));
        assert!(matches!(rx.check(Some(&bad[..7])), E2eStatus::Error(E2eError::WrongLength { expected: 8, found: 7 })));
        let s = rx.stats();
        assert_eq!((s.repeated, s.wrong_sequence, s.wrong_crc, s.wrong_length, s.lost), (1, 1, 1, 1, 2 + 4));
    }

    #[test]
    fn receiver_timeout_and_recovery() {
        let mut p = Protector::new(IDS);
        let mut rx = Receiver::new(config());
        rx.check(Some(&frame(&mut p, [0; 6])));
        assert_eq!(rx.check(Some(&frame(&mut p, [0; 6]))), E2eStatus::Ok);
        for _ in 0..4 {
            assert_eq!(rx.check(None), E2eStatus::NoNewData);
        }
        assert_eq!(rx.check(None), E2eStatus::Timeout, "5th silent cycle > 4");
        assert_eq!(rx.check(None), E2eStatus::Timeout, "stays timed out");
        assert_eq!(rx.stats().timeouts, 1);
        // Recovery: Initial, then Ok.
        assert_eq!(rx.check(Some(&frame(&mut p, [0; 6]))), E2eStatus::Initial);
        assert_eq!(rx.check(Some(&frame(&mut p, [0; 6]))), E2eStatus::Ok);
    }

    #[test]
    fn repeated_frames_time_out_too() {
        let mut p = Protector::new(IDS);
        let mut rx = Receiver::new(config());
        rx.check(Some(&frame(&mut p, [0; 6])));
        let f = frame(&mut p, [0; 6]);
        assert_eq!(rx.check(Some(&f)), E2eStatus::Ok);
        for _ in 0..4 {
            assert_eq!(rx.check(Some(&f)), E2eStatus::Repeated);
        }
        assert_eq!(rx.check(Some(&f)), E2eStatus::Timeout);
        // The frozen sender's frames stay unusable.
        assert_eq!(rx.check(Some(&f)), E2eStatus::Initial);
        assert_eq!(rx.check(Some(&f)), E2eStatus::Repeated);
    }
}
