//! Which channels of an OpenEXR file gleam reads (`files::decode_exr`):
//! `R`, `G`, `B` with or without a layer prefix, in any part, in any case,
//! else `Y` as grey; a clear error naming the channels otherwise.

use exr::prelude::*;
use gleam_core::glam::Vec3;
use gleam_peer::files::{decode_exr, FileError};
use std::io::Cursor;
use std::path::Path;

/// Width and height: not square, so a swapped axis would show.
const W: usize = 5;
const H: usize = 3;

/// A value distinct for every pixel and channel tag.
fn value(tag: f32, k: usize) -> f32 {
    tag + k as f32 / 16.0
}

fn channel(name: &str, tag: f32) -> AnyChannel<FlatSamples> {
    AnyChannel::new(name, FlatSamples::F32((0..W * H).map(|k| value(tag, k)).collect()))
}

fn layer(name: &str, channels: Vec<AnyChannel<FlatSamples>>) -> Layer<AnyChannels<FlatSamples>> {
    Layer::new(Vec2(W, H), LayerAttributes::named(name), Encoding::FAST_LOSSLESS, AnyChannels::sort(SmallVec::from_vec(channels)))
}

fn one_part(channels: Vec<AnyChannel<FlatSamples>>) -> Vec<u8> {
    let mut out = Cursor::new(Vec::new());
    Image::from_layer(layer("main", channels)).write().to_buffered(&mut out).expect("write exr");
    out.into_inner()
}

fn decode(bytes: &[u8]) -> std::result::Result<gleam_core::view::RgbImage, FileError> {
    decode_exr(bytes, Path::new("test.exr"))
}

/// Every pixel is `(value(r), value(g), value(b))`.
fn assert_rgb(what: &str, img: &gleam_core::view::RgbImage, (r, g, b): (f32, f32, f32)) {
    assert_eq!((img.width, img.height), (W, H), "{what}");
    for (k, p) in img.pixels.iter().enumerate() {
        assert_eq!(*p, Vec3::new(value(r, k), value(g, k), value(b, k)), "{what}: pixel {k}");
    }
}

/// One part's channels (each `channel(name, tag)`) and the tags of the
/// channels read as R, G and B.
struct Case {
    /// What the case checks.
    what: &'static str,
    /// The file's channels: name and tag.
    channels: &'static [(&'static str, f32)],
    /// Tags expected in R, G and B.
    rgb: (f32, f32, f32),
}

const CASES: &[Case] = &[
    Case { what: "R, G, B and alpha", channels: &[("R", 1.0), ("G", 2.0), ("B", 3.0), ("A", 9.0)], rgb: (1.0, 2.0, 3.0) },
    Case {
        what: "a prefixed layer",
        channels: &[("diffuse.R", 1.0), ("diffuse.G", 2.0), ("diffuse.B", 3.0), ("A", 9.0)],
        rgb: (1.0, 2.0, 3.0),
    },
    Case {
        what: "Blender's multilayer names: the prefix is everything before the last dot",
        channels: &[
            ("ViewLayer.Combined.R", 4.0),
            ("ViewLayer.Combined.G", 5.0),
            ("ViewLayer.Combined.B", 6.0),
            ("ViewLayer.Depth.Z", 9.0),
        ],
        rgb: (4.0, 5.0, 6.0),
    },
    Case {
        what: "unprefixed R, G, B before a layer (\"Albedo.B\" comes before \"B\" in the file)",
        channels: &[("Albedo.R", 4.0), ("Albedo.G", 5.0), ("Albedo.B", 6.0), ("R", 1.0), ("G", 2.0), ("B", 3.0)],
        rgb: (1.0, 2.0, 3.0),
    },
    Case {
        what: "a set missing B passed over for the next full set",
        channels: &[("a.R", 7.0), ("a.G", 8.0), ("b.R", 1.0), ("b.G", 2.0), ("b.B", 3.0)],
        rgb: (1.0, 2.0, 3.0),
    },
    Case { what: "lower-case names", channels: &[("r", 1.0), ("g", 2.0), ("b", 3.0)], rgb: (1.0, 2.0, 3.0) },
    Case { what: "luminance alone, as grey", channels: &[("Y", 1.0), ("A", 9.0)], rgb: (1.0, 1.0, 1.0) },
    Case {
        what: "R, G, B in any layer before luminance",
        channels: &[("Y", 7.0), ("beauty.R", 1.0), ("beauty.G", 2.0), ("beauty.B", 3.0)],
        rgb: (1.0, 2.0, 3.0),
    },
    Case {
        what: "a luminance-chroma image: its luminance as grey (its chroma not read, with a warning)",
        channels: &[("Y", 1.0), ("RY", 7.0), ("BY", 8.0)],
        rgb: (1.0, 1.0, 1.0),
    },
];

#[test]
fn single_part_files_read_the_channels_the_rules_pick() {
    for case in CASES {
        let channels = case.channels.iter().map(|&(n, t)| channel(n, t)).collect();
        let img = decode(&one_part(channels)).unwrap_or_else(|e| panic!("{}: {e}", case.what));
        assert_rgb(case.what, &img, case.rgb);
    }
}

#[test]
fn rgb_in_a_later_part_is_read() {
    let attrs = ImageAttributes::new(IntegerBounds::from_dimensions(Vec2(W, H)));
    let image = Image::empty(attrs)
        .with_layer(layer("depth", vec![channel("Z", 9.0)]))
        .with_layer(layer("beauty", vec![channel("R", 1.0), channel("G", 2.0), channel("B", 3.0)]));
    let mut out = Cursor::new(Vec::new());
    image.write().to_buffered(&mut out).expect("write exr");
    let img = decode(out.get_ref()).expect("decodes");
    assert_rgb("a later part", &img, (1.0, 2.0, 3.0));
}

#[test]
fn half_and_integer_samples_are_widened() {
    let half: Vec<f16> = (0..W * H).map(|k| f16::from_f32(value(1.0, k))).collect();
    let uint: Vec<u32> = (0..W * H).map(|k| 100 + k as u32).collect();
    let img = decode(&one_part(vec![
        AnyChannel::new("R", FlatSamples::F16(half)),
        AnyChannel::new("G", FlatSamples::U32(uint)),
        channel("B", 3.0),
    ]))
    .expect("decodes");
    for (k, p) in img.pixels.iter().enumerate() {
        // value(1, k) = 1 + k/16 is exact in half precision for k < 16.
        assert_eq!(*p, Vec3::new(value(1.0, k), 100.0 + k as f32, value(3.0, k)), "pixel {k}");
    }
}

#[test]
fn no_colour_channels_is_a_clear_error() {
    let e = decode(&one_part(vec![channel("A", 1.0), channel("Z", 2.0), channel("a.R", 3.0)])).expect_err("no colour");
    assert!(matches!(e, FileError::ExrChannels { .. }), "{e}");
    let msg = e.to_string();
    assert!(msg.starts_with("test.exr: no R, G and B channels"), "{msg}");
    assert!(msg.contains("part 0: A, Z, a.R"), "{msg}");
}
