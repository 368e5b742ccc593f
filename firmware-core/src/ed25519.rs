//! Ed25519 signature check of a weight image (RFC 8032 §5.1.7), panic-free.
//!
//! The curve arithmetic is curve25519-dalek's and the hash RustCrypto's
//! SHA-512; this module only states the verification equation. It uses
//! dalek's constant-time scalar multiplications, `[s]B − [k]A`, rather than
//! its variable-time double-base one (which `ed25519-dalek` calls): that one
//! indexes its NAF lookup table with a digit the optimiser cannot bound, so a
//! bounds-check panic stays reachable and the panic-freedom proof fails. Its
//! cost is about twice the time, once per download, on a check that is never
//! on the control path. ed25519-compact 2.6 and salty 0.3 leave reachable
//! bounds checks in their SHA-512 and scalar multiplication, so neither
//! serves.
//!
//! The check is strict (as `ed25519-dalek`'s `verify_strict`): `s` must be
//! canonical (< ℓ), and neither the public key A nor the commitment R may be
//! a point of small order, so a key or signature built from the torsion
//! subgroup cannot pass for every message.

use crate::uds::{ImageVerifier, SIGNATURE_LEN};
use curve25519_dalek::edwards::{CompressedEdwardsY, EdwardsPoint};
use curve25519_dalek::scalar::Scalar;
use sha2::{Digest, Sha512};

/// Bytes of an Ed25519 public key.
pub const PUBLIC_KEY_LEN: usize = 32;

/// Whether `signature` (R ‖ s) is a valid Ed25519 signature of `message`
/// under `public_key` (RFC 8032 §5.1.7, cofactorless, strict).
#[must_use]
pub fn verify(public_key: &[u8; PUBLIC_KEY_LEN], message: &[u8], signature: &[u8; SIGNATURE_LEN]) -> bool {
    let (r_bytes, s_bytes) = split(signature);
    let Some(a) = CompressedEdwardsY(*public_key).decompress() else {
        return false;
    };
    let Some(r) = CompressedEdwardsY(r_bytes).decompress() else {
        return false;
    };
    if a.is_small_order() || r.is_small_order() {
        return false;
    }
    let Some(s) = Option::<Scalar>::from(Scalar::from_canonical_bytes(s_bytes)) else {
        return false;
    };
    // k = SHA-512(R ‖ A ‖ M) mod ℓ.
    let digest: [u8; 64] =
        Sha512::new().chain_update(r_bytes).chain_update(public_key).chain_update(message).finalize().into();
    let k = Scalar::from_bytes_mod_order_wide(&digest);
    // [s]B = R + [k]A  ⇔  [s]B − [k]A = R, compared encoded as RFC 8032 does.
    #[allow(
        clippy::arithmetic_side_effects,
        reason = "curve group operations, not integer arithmetic: nothing to overflow"
    )]
    let check = EdwardsPoint::mul_base(&s) - a * k;
    check.compress().0 == r_bytes
}

/// R and s of a signature.
fn split(signature: &[u8; SIGNATURE_LEN]) -> ([u8; 32], [u8; 32]) {
    let (r, s) = signature.split_at(32);
    (r.try_into().unwrap_or([0; 32]), s.try_into().unwrap_or([0; 32]))
}

/// The ECU's image check: Ed25519 under the key it was built with.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Ed25519Verifier {
    /// The public key images must be signed for.
    pub public_key: [u8; PUBLIC_KEY_LEN],
}

impl Ed25519Verifier {
    /// A verifier for `public_key`.
    #[must_use]
    pub const fn new(public_key: [u8; PUBLIC_KEY_LEN]) -> Self {
        Self { public_key }
    }
}

impl ImageVerifier for Ed25519Verifier {
    fn verify(&self, blob: &[u8], signature: &[u8; SIGNATURE_LEN]) -> bool {
        verify(&self.public_key, blob, signature)
    }
}

#[cfg(test)]
mod tests;
