//! One bit-flag type definition for the fault bytes of GUIDANCE and
//! POLICY_STATUS: [`crate::flags_u8!`] writes the struct, its named bits and the
//! operations, so both carry the same API and the same checks.
//!
//! Hand-written rather than the `bitflags` crate: that crate's `Debug` text
//! and its `all()`/`empty()` functions differ from what the ECU's logs, the
//! DBC check and the tests read, and this is all the API the codecs need.

/// Declares a `u8` bit-flag type: `flags_u8! { /// doc  pub struct Name { /// doc  BIT = 1 << 0; … } }`
/// gives the named constants, `NONE`, `ALL` (the defined bits), `bits`,
/// `from_bits` (refusing reserved bits), `contains`, `is_empty`, `insert`
/// and `|`.
#[macro_export]
macro_rules! flags_u8 {
    (
        $(#[$meta:meta])*
        pub struct $name:ident {
            $($(#[$bit_meta:meta])* $bit:ident = $value:expr;)+
        }
    ) => {
        $(#[$meta])*
        #[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash)]
        pub struct $name(u8);

        impl $name {
            $($(#[$bit_meta])* pub const $bit: Self = Self($value);)+
            /// Bits that are defined.
            pub const ALL: Self = Self(0 $(| $value)+);
            /// No bit set.
            pub const NONE: Self = Self(0);

            /// The raw bits.
            #[must_use]
            pub const fn bits(self) -> u8 {
                self.0
            }

            /// From raw bits; `None` if a reserved bit is set.
            #[must_use]
            pub const fn from_bits(bits: u8) -> Option<Self> {
                if bits & !Self::ALL.0 == 0 {
                    Some(Self(bits))
                } else {
                    None
                }
            }

            /// Whether all bits of `other` are set.
            #[must_use]
            pub const fn contains(self, other: Self) -> bool {
                self.0 & other.0 == other.0
            }

            /// Whether no bit is set.
            #[must_use]
            pub const fn is_empty(self) -> bool {
                self.0 == 0
            }

            /// Sets the bits of `other`.
            pub fn insert(&mut self, other: Self) {
                self.0 |= other.0;
            }
        }

        impl core::ops::BitOr for $name {
            type Output = Self;
            fn bitor(self, rhs: Self) -> Self {
                Self(self.0 | rhs.0)
            }
        }
    };
}

#[cfg(test)]
mod tests {
    crate::flags_u8! {
        /// A test type.
        pub struct Two {
            /// Bit 0.
            A = 1 << 0;
            /// Bit 2.
            B = 1 << 2;
        }
    }

    #[test]
    fn defined_bits_reserved_bits_and_operations() {
        assert_eq!(Two::ALL.bits(), 0b101);
        assert_eq!(Two::from_bits(0b100), Some(Two::B));
        assert_eq!(Two::from_bits(0b010), None, "a reserved bit is refused");
        let mut f = Two::NONE;
        assert!(f.is_empty());
        f.insert(Two::A);
        assert!(f.contains(Two::A) && !f.contains(Two::A | Two::B));
        assert_eq!((f | Two::B).bits(), 0b101);
    }
}
