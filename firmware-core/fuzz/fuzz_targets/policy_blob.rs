//! The weight blob from arbitrary bytes (the fuzz input is the body; the
//! CRC is appended, so that decoding and validation are what is fuzzed).
//! Checked: no panic; a blob that validates runs every plan (reference,
//! blocked, prepared) to the same decision bit for bit on inputs drawn from
//! the same bytes, and refuses a non-finite input.
#![no_main]
use firmware_core::crc::crc32;
use firmware_core::policy::{Inference, InputError, Kernel, Policy, Scratch};
use libfuzzer_sys::fuzz_target;

const N: usize = 4096;

fn bits(r: &Inference) -> (i32, u32, u32, u32) {
    (r.output_q, r.y.to_bits(), r.alpha.to_bits(), r.angle_deg.to_bits())
}

fuzz_target!(|body: &[u8]| {
    let mut blob = body.to_vec();
    blob.extend_from_slice(&crc32(body).to_le_bytes());
    let Ok(p) = Policy::<N>::from_bytes(&blob) else { return };
    let n = p.input_len();
    let mut s = Box::new(Scratch::<N>::new());
    let mut s2 = Box::new(Scratch::<N>::new());
    let mut prep = p.prepare(&mut s2);
    for k in 0..3_u8 {
        // Values from the body's bytes, spread over ±8 (the normalised
        // inputs' range and past it).
        let x: Vec<f32> = (0..n)
            .map(|i| f32::from(body.get((i * 7 + usize::from(k)) % body.len()).copied().unwrap_or(0) as i8) / 16.0)
            .collect();
        let want = p.infer_with(&x, &mut s, Kernel::Portable).expect("a finite input of the right length");
        assert_eq!(bits(&p.infer_with(&x, &mut s, Kernel::Dsp).unwrap()), bits(&want), "blocked plan");
        assert_eq!(bits(&prep.infer_with(&x, Kernel::Dsp).unwrap()), bits(&want), "prepared plan");
        assert!((0.0..=1.0).contains(&want.alpha), "α {}", want.alpha);
    }
    let mut bad = vec![0.0_f32; n];
    bad[n - 1] = f32::NAN;
    assert_eq!(prep.infer(&bad), Err(InputError::NonFinite { index: n - 1 }));
});
