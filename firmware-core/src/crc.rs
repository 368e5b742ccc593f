//! CRC routines, table driven, `const`-built, panic free.
//!
//! CRC-8 uses a 256-entry table (one lookup per byte: it runs on every
//! frame); CRC-32 a 16-entry one (two lookups per byte, 64 bytes of flash
//! instead of 1 KiB: it runs once per boot over the weight blob, where an
//! ECU image's flash is what counts).
//!
//! * [`crc8_h2f`]: AUTOSAR CRC-8H2F, the CRC of E2E Profile 2
//!   (AUTOSAR SWS CRC Library, `Crc_CalculateCRC8H2F`): polynomial 0x2F,
//!   initial value 0xFF, final XOR 0xFF, no reflection, check value
//!   ("123456789") 0xDF.
//! * [`crc32`]: IEEE 802.3 CRC-32 (`Crc_CalculateCRC32`): reflected
//!   polynomial 0xEDB88320, initial 0xFFFFFFFF, final XOR 0xFFFFFFFF, check
//!   value 0xCBF43926. Used for the weight blob.
//!
//! Both accept a running value so a CRC can be computed over several slices,
//! as the AUTOSAR API's `IsFirstCall = FALSE` does.

/// CRC-8H2F generator polynomial (normal form, x⁸ implicit).
pub const CRC8_H2F_POLY: u8 = 0x2F;
/// CRC-8H2F initial value and final XOR value.
pub const CRC8_H2F_INIT: u8 = 0xFF;

// Evaluated at compile time only (the tables are statics): a panic here
// would be a build error, never a run-time one.
#[allow(clippy::indexing_slicing, clippy::arithmetic_side_effects)]
const fn crc8_table(poly: u8) -> [u8; 256] {
    let mut table = [0_u8; 256];
    let mut i = 0_usize;
    while i < 256 {
        #[allow(clippy::cast_possible_truncation)]
        let mut c = i as u8;
        let mut bit = 0;
        while bit < 8 {
            c = if c & 0x80 != 0 { (c << 1) ^ poly } else { c << 1 };
            bit += 1;
        }
        table[i] = c;
        i += 1;
    }
    table
}

// Evaluated at compile time only (the tables are statics): a panic here
// would be a build error, never a run-time one.
#[allow(clippy::indexing_slicing, clippy::arithmetic_side_effects)]
const fn crc32_nibble_table() -> [u32; 16] {
    let mut table = [0_u32; 16];
    let mut i = 0_usize;
    while i < 16 {
        #[allow(clippy::cast_possible_truncation)]
        let mut c = i as u32;
        let mut bit = 0;
        while bit < 4 {
            c = if c & 1 != 0 { (c >> 1) ^ 0xEDB8_8320 } else { c >> 1 };
            bit += 1;
        }
        table[i] = c;
        i += 1;
    }
    table
}

static CRC8_H2F_TABLE: [u8; 256] = crc8_table(CRC8_H2F_POLY);
/// CRC-32 of each 4-bit value (reflected, so the low nibble goes first).
static CRC32_NIBBLE: [u32; 16] = crc32_nibble_table();

/// Running CRC-8H2F state (the value *before* the final XOR).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Crc8H2f(u8);

impl Default for Crc8H2f {
    fn default() -> Self {
        Self::new()
    }
}

impl Crc8H2f {
    /// A CRC at its initial value 0xFF.
    #[must_use]
    pub const fn new() -> Self {
        Self(CRC8_H2F_INIT)
    }

    /// Feeds bytes.
    #[must_use]
    pub fn update(self, data: &[u8]) -> Self {
        let mut c = self.0;
        for &b in data {
            c = *CRC8_H2F_TABLE.get(usize::from(c ^ b)).unwrap_or(&0);
        }
        Self(c)
    }

    /// The CRC value (after the final XOR 0xFF).
    #[must_use]
    pub const fn finish(self) -> u8 {
        self.0 ^ CRC8_H2F_INIT
    }
}

/// CRC-8H2F of `data` (AUTOSAR `Crc_CalculateCRC8H2F` with `IsFirstCall`).
#[must_use]
pub fn crc8_h2f(data: &[u8]) -> u8 {
    Crc8H2f::new().update(data).finish()
}

/// Running IEEE CRC-32 state (before the final XOR).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Crc32(u32);

impl Default for Crc32 {
    fn default() -> Self {
        Self::new()
    }
}

impl Crc32 {
    /// A CRC at its initial value 0xFFFF_FFFF.
    #[must_use]
    pub const fn new() -> Self {
        Self(0xFFFF_FFFF)
    }

    /// Feeds bytes.
    #[must_use]
    pub fn update(self, data: &[u8]) -> Self {
        let mut c = self.0;
        let step = |c: u32| CRC32_NIBBLE.get((c & 0xF) as usize).copied().unwrap_or(0) ^ (c >> 4);
        for &b in data {
            c = step(step(c ^ u32::from(b)));
        }
        Self(c)
    }

    /// The CRC value (after the final XOR).
    #[must_use]
    pub const fn finish(self) -> u32 {
        self.0 ^ 0xFFFF_FFFF
    }
}

/// IEEE CRC-32 of `data`.
#[must_use]
pub fn crc32(data: &[u8]) -> u32 {
    Crc32::new().update(data).finish()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// AUTOSAR SWS CRC Library, "8-bit 0x2F polynomial CRC calculation",
    /// check values table.
    #[test]
    fn crc8_h2f_autosar_check_vectors() {
        let vectors: [(&[u8], u8); 7] = [
            (&[0x00, 0x00, 0x00, 0x00], 0x12),
            (&[0xF2, 0x01, 0x83], 0xC2),
            (&[0x0F, 0xAA, 0x00, 0x55], 0xC6),
            (&[0x00, 0xFF, 0x55, 0x11], 0x77),
            (&[0x33, 0x22, 0x55, 0xAA, 0xBB, 0xCC, 0xDD, 0xEE, 0xFF], 0x11),
            (&[0x92, 0x6B, 0x55], 0x33),
            (&[0xFF, 0xFF, 0xFF, 0xFF], 0x6C),
        ];
        for (data, want) in vectors {
            assert_eq!(crc8_h2f(data), want, "CRC-8H2F of {data:02X?}");
        }
        assert_eq!(crc8_h2f(b"123456789"), 0xDF, "catalogue check value");
    }

    #[test]
    fn crc8_h2f_is_incremental() {
        let whole = crc8_h2f(&[0x33, 0x22, 0x55, 0xAA, 0xBB, 0xCC, 0xDD, 0xEE, 0xFF]);
        let split = Crc8H2f::new().update(&[0x33, 0x22, 0x55]).update(&[0xAA, 0xBB, 0xCC, 0xDD, 0xEE, 0xFF]).finish();
        assert_eq!(whole, split);
    }

    /// AUTOSAR SWS CRC Library, "32-bit CRC calculation" check values.
    #[test]
    fn crc32_autosar_check_vectors() {
        let vectors: [(&[u8], u32); 7] = [
            (&[0x00, 0x00, 0x00, 0x00], 0x2144_DF1C),
            (&[0xF2, 0x01, 0x83], 0x24AB_9D77),
            (&[0x0F, 0xAA, 0x00, 0x55], 0xB6C9_B287),
            (&[0x00, 0xFF, 0x55, 0x11], 0x32A0_6212),
            (&[0x33, 0x22, 0x55, 0xAA, 0xBB, 0xCC, 0xDD, 0xEE, 0xFF], 0xB0AE_863D),
            (&[0x92, 0x6B, 0x55], 0x9CDE_A29B),
            (&[0xFF, 0xFF, 0xFF, 0xFF], 0xFFFF_FFFF),
        ];
        for (data, want) in vectors {
            assert_eq!(crc32(data), want, "CRC-32 of {data:02X?}");
        }
        assert_eq!(crc32(b"123456789"), 0xCBF4_3926);
    }

    /// The nibble table against the bit-at-a-time definition, over every
    /// byte value at every running state the data drives it through.
    #[test]
    fn crc32_nibble_table_equals_bitwise_definition() {
        fn bitwise(data: &[u8]) -> u32 {
            let mut c = 0xFFFF_FFFF_u32;
            for &b in data {
                c ^= u32::from(b);
                for _ in 0..8 {
                    c = if c & 1 != 0 { (c >> 1) ^ 0xEDB8_8320 } else { c >> 1 };
                }
            }
            c ^ 0xFFFF_FFFF
        }
        let data: [u8; 1031] = core::array::from_fn(|i| (i.wrapping_mul(193) ^ (i >> 3)) as u8);
        for len in [0, 1, 2, 3, 255, 256, 1031] {
            assert_eq!(crc32(&data[..len]), bitwise(&data[..len]), "length {len}");
        }
        let split = Crc32::new().update(&data[..500]).update(&data[500..]).finish();
        assert_eq!(split, bitwise(&data));
    }
}
