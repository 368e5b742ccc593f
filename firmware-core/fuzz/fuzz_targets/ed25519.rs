//! The image signature check against ed25519-compact. Input: a key seed (32
//! bytes), a flip selector (2 bytes), then the message. Checked: no panic;
//! the signer's own signature verifies; with one bit of the signature, key
//! or message flipped it does not; and an arbitrary (key, signature) pair
//! read from the input is accepted only where ed25519-compact accepts it too
//! (the check is the stricter: it also refuses small-order keys).
#![no_main]
use ed25519_compact::{KeyPair, PublicKey, Seed, Signature};
use firmware_core::ed25519::verify;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((seed, rest)) = data.split_first_chunk::<32>() else { return };
    let Some((flip, message)) = rest.split_first_chunk::<2>() else { return };
    // The reference refuses the all-zero seed.
    let Ok(kp) = KeyPair::try_from_seed(Seed::new(*seed)) else { return };
    let (mut pk, mut sig, mut msg) = (*kp.pk, *kp.sk.sign(message, None), message.to_vec());
    assert!(verify(&pk, &msg, &sig), "a genuine signature was refused");
    let bit = usize::from(u16::from_le_bytes(*flip)) % (8 * (96 + msg.len()));
    let (byte, mask) = (bit / 8, 1_u8 << (bit % 8));
    match byte {
        0..=63 => sig[byte] ^= mask,
        64..=95 => pk[byte - 64] ^= mask,
        _ => msg[byte - 96] ^= mask,
    }
    assert!(!verify(&pk, &msg, &sig), "a signature with bit {bit} flipped was accepted");
    // The message's own bytes as a key and a signature.
    if let (Some(key), Some(forged)) =
        (message.first_chunk::<32>(), message.get(32..).and_then(|m| m.first_chunk::<64>()))
    {
        if verify(key, message, forged) {
            assert!(PublicKey::new(*key).verify(message, &Signature::new(*forged)).is_ok());
        }
    }
});
