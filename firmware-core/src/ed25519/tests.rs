use super::*;
use ed25519_compact::{KeyPair, Seed};
use proptest::prelude::*;

fn hex<const N: usize>(s: &str) -> [u8; N] {
    let mut out = [0_u8; N];
    for (i, b) in out.iter_mut().enumerate() {
        *b = u8::from_str_radix(&s[2 * i..2 * i + 2], 16).unwrap();
    }
    out
}

/// RFC 8032 §7.1, TEST 1 (empty message) and TEST 2 (one byte).
const RFC8032: [(&str, &str, &[u8], &str); 2] = [
    (
        "9d61b19deffd5a60ba844af492ec2cc44449c5697b326919703bac031cae7f60",
        "d75a980182b10ab7d54bfed3c964073a0ee172f3daa62325af021a68f707511a",
        b"",
        "e5564300c360ac729086e2cc806e828a84877f1eb8e5d974d873e065224901555fb8821590a33bacc61e39701cf9b46bd25bf5f0595bbe24655141438e7a100b",
    ),
    (
        "4ccd089b28ff96da9db6c346ec114e0f5b8a319f35aba624da8cf6ed4fb8a6fb",
        "3d4017c3e843895a92b70aa74d1b7ebc9c982ccf2ec4968cc0cd55f12af4660c",
        &[0x72],
        "92a009a9f0d4cab8720e820b5f642540a2b27b5416503f8fb3762223ebdb69da085ac1e43e15996e458f3613d0f11d8c387b2eaeb4302aeeb00d291612bb0c00",
    ),
];

#[test]
fn rfc8032_vectors_verify_and_match_the_signer() {
    for (secret, public, message, signature) in RFC8032 {
        let (pk, sig) = (hex::<32>(public), hex::<64>(signature));
        assert!(verify(&pk, message, &sig));
        let kp = KeyPair::from_seed(Seed::new(hex::<32>(secret)));
        assert_eq!(*kp.pk, pk);
        assert_eq!(*kp.sk.sign(message, None), sig);
        let mut other = message.to_vec();
        other.push(0);
        assert!(!verify(&pk, &other, &sig));
    }
}

/// ℓ, the order of the base point, little-endian.
const ELL: [u8; 32] = [
    0xed, 0xd3, 0xf5, 0x5c, 0x1a, 0x63, 0x12, 0x58, 0xd6, 0x9c, 0xf7, 0xa2, 0xde, 0xf9, 0xde, 0x14, 0, 0, 0, 0, 0, 0,
    0, 0, 0, 0, 0, 0, 0, 0, 0, 0x10,
];

#[test]
fn a_non_canonical_s_is_refused() {
    let (_, public, message, signature) = RFC8032[0];
    let (pk, mut sig) = (hex::<32>(public), hex::<64>(signature));
    // s + ℓ: the same residue, not its canonical encoding.
    let mut carry = 0_u16;
    for (s, l) in sig[32..].iter_mut().zip(ELL) {
        let sum = u16::from(*s) + u16::from(l) + carry;
        *s = sum as u8;
        carry = sum >> 8;
    }
    assert_eq!(carry, 0);
    assert!(!verify(&pk, message, &sig));
}

#[test]
fn small_order_keys_and_commitments_are_refused() {
    // The identity (0, 1): with it as A and R, s = 0 satisfies the
    // cofactorless equation for every message.
    let mut identity = [0_u8; 32];
    identity[0] = 1;
    let mut sig = [0_u8; 64];
    sig[..32].copy_from_slice(&identity);
    assert!(!verify(&identity, b"any image", &sig));
    // A point of order 2, (0, −1), as the key of a real signature.
    let mut minus_one = [0xFF_u8; 32];
    minus_one[0] = 0xEC;
    minus_one[31] = 0x7F;
    let (_, _, message, signature) = RFC8032[0];
    assert!(!verify(&minus_one, message, &hex::<64>(signature)));
    // A y with no point on the curve (y = 2).
    let mut off_curve = [0_u8; 32];
    off_curve[0] = 2;
    assert!(!verify(&off_curve, message, &hex::<64>(signature)));
}

#[test]
fn the_image_verifier_checks_under_its_key() {
    let kp = KeyPair::from_seed(Seed::new([7; 32]));
    let blob = [0x5A_u8; 1000];
    let sig = *kp.sk.sign(blob, None);
    assert!(Ed25519Verifier::new(*kp.pk).verify(&blob, &sig));
    let other = KeyPair::from_seed(Seed::new([8; 32]));
    assert!(!Ed25519Verifier::new(*other.pk).verify(&blob, &sig));
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn agrees_with_ed25519_compact(seed: [u8; 32], message in proptest::collection::vec(any::<u8>(), 0..300),
                                   flip in 0_usize..(8 * (64 + 32 + 300)), tamper: bool) {
        let kp = KeyPair::try_from_seed(Seed::new(seed));
        prop_assume!(kp.is_ok(), "the all-zero seed");
        let kp = kp.unwrap();
        let mut pk = *kp.pk;
        let mut sig = *kp.sk.sign(&message, None);
        let mut message = message;
        if tamper {
            // One flipped bit anywhere in the signature, key or message.
            let (byte, bit) = (flip / 8, flip % 8);
            if byte < 64 {
                sig[byte] ^= 1 << bit;
            } else if byte < 96 {
                pk[byte - 64] ^= 1 << bit;
            } else if !message.is_empty() {
                let i = (byte - 96) % message.len();
                message[i] ^= 1 << bit;
            } else {
                message.push(1 << bit);
            }
        }
        let theirs = ed25519_compact::PublicKey::new(pk).verify(&message, &ed25519_compact::Signature::new(sig)).is_ok();
        prop_assert_eq!(verify(&pk, &message, &sig), theirs);
        prop_assert_eq!(theirs, !tamper);
    }
}
