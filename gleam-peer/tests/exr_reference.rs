//! The EXR decoder against the reference implementation: what OpenEXR 3.5.3
//! decodes from the embedded default map (DWAB, as the shared maps are),
//! recorded by `tests/data/make-openexr-reference.py` in
//! `tests/data/openexr-reference.txt`. The expected figures come from
//! OpenEXR, not from the code under test.
//!
//! DWAB is lossy: decoders may round its inverse transform differently. The
//! `exr` crate was found to differ from OpenEXR in about 0.03 % of the
//! channel values of each shared map, by at most 7 half-float steps (0.46 %
//! relative), with every other value the same bit for bit. The bounds below
//! allow that, and catch what would matter: a channel swapped or dropped, a
//! block misplaced, a bright source decoded wrong.

use gleam_peer::files;
use std::path::Path;

/// A half float's value, from its bits (exact in f32).
fn half_to_f32(bits: u16) -> f32 {
    let sign = if bits & 0x8000 != 0 { -1.0 } else { 1.0 };
    let exp = i32::from((bits >> 10) & 0x1f);
    let mant = f32::from(bits & 0x3ff);
    match exp {
        0 => sign * mant * 2f32.powi(-24),
        31 if mant == 0.0 => sign * f32::INFINITY,
        31 => f32::NAN,
        _ => sign * (1.0 + mant / 1024.0) * 2f32.powi(exp - 15),
    }
}

#[test]
fn half_to_f32_matches_known_values() {
    assert_eq!(half_to_f32(0x3c00), 1.0);
    assert_eq!(half_to_f32(0xc000), -2.0);
    assert_eq!(half_to_f32(0x7bff), 65504.0);
    assert_eq!(half_to_f32(0x0001), 2f32.powi(-24));
    assert_eq!(half_to_f32(0x3555), 0.333_251_95);
}

#[test]
fn decode_matches_openexr() {
    let text = include_str!("data/openexr-reference.txt");
    let img = files::decode_exr(gleam_peer::DEFAULT_ENV_EXR, Path::new("default-env.exr")).expect("embedded map decodes");
    let (mut rows, mut values, mut identical) = (0usize, 0usize, 0usize);
    for (n, line) in text.lines().enumerate() {
        let f: Vec<&str> = line.split_whitespace().collect();
        let at = || format!("openexr-reference.txt line {}", n + 1);
        let num = |i: usize| -> f64 { f[i].parse().unwrap_or_else(|_| panic!("{}: field {i} is not a number", at())) };
        match f.first().copied() {
            None | Some("#") => {}
            Some("size") => assert_eq!((img.width, img.height), (num(1) as usize, num(2) as usize), "{}", at()),
            Some("row") => {
                let j = num(1) as usize;
                for c in 0..3 {
                    let (sum, abs) = (num(2 + 2 * c), num(3 + 2 * c));
                    let ours: f64 = (0..img.width).map(|i| f64::from(img.pixels[j * img.width + i][c])).sum();
                    // A few values a row may differ by a few half-float steps
                    // (each 2^-10 of the value): far below 1e-4 of the row's
                    // absolute sum. A misplaced block or channel is far above.
                    assert!((ours - sum).abs() <= 1e-4 * abs + 1e-9, "row {j} channel {c}: sum {ours} against OpenEXR's {sum} ({})", at());
                }
                rows += 1;
            }
            Some("value") => {
                let (x, y, c) = (num(1) as usize, num(2) as usize, num(3) as usize);
                let bits = u16::from_str_radix(f[4], 16).unwrap_or_else(|_| panic!("{}: bad bits", at()));
                let want = half_to_f32(bits);
                let got = img.pixels[y * img.width + x][c];
                // At most 8 half-float steps apart (or 8 subnormal steps).
                let tol = 8.0 * (want.abs() * 2f32.powi(-10)).max(2f32.powi(-24));
                assert!((got - want).abs() <= tol, "pixel ({x}, {y}) channel {c}: {got} against OpenEXR's {want} ({})", at());
                values += 1;
                identical += usize::from(got == want);
            }
            Some(other) => panic!("{}: unknown record `{other}`", at()),
        }
    }
    assert_eq!((rows, values), (img.height, 1024 + 32), "the reference file is complete");
    // 0.03 % of the values differ in the whole map; of the 1056 sampled, allow 1 %.
    assert!(identical * 100 >= values * 99, "only {identical} of {values} sampled values are OpenEXR's bit for bit");
    println!("{rows} row sums agree; {identical} of {values} sampled values are OpenEXR's bit for bit");
}
