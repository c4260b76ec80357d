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
fn assert_rgb(img: &gleam_core::view::RgbImage, r: f32, g: f32, b: f32) {
    assert_eq!((img.width, img.height), (W, H));
    for (k, p) in img.pixels.iter().enumerate() {
        assert_eq!(*p, Vec3::new(value(r, k), value(g, k), value(b, k)), "pixel {k}");
    }
}

#[test]
fn plain_rgb_with_alpha_is_read() {
    let img = decode(&one_part(vec![channel("R", 1.0), channel("G", 2.0), channel("B", 3.0), channel("A", 9.0)])).expect("decodes");
    assert_rgb(&img, 1.0, 2.0, 3.0);
}

#[test]
fn a_prefixed_layer_is_read() {
    let img = decode(&one_part(vec![channel("diffuse.R", 1.0), channel("diffuse.G", 2.0), channel("diffuse.B", 3.0), channel("A", 9.0)]))
        .expect("decodes");
    assert_rgb(&img, 1.0, 2.0, 3.0);
    // Blender's multilayer names: the prefix is everything before the last dot.
    let img = decode(&one_part(vec![
        channel("ViewLayer.Combined.R", 4.0),
        channel("ViewLayer.Combined.G", 5.0),
        channel("ViewLayer.Combined.B", 6.0),
        channel("ViewLayer.Depth.Z", 9.0),
    ]))
    .expect("decodes");
    assert_rgb(&img, 4.0, 5.0, 6.0);
}

#[test]
fn unprefixed_rgb_comes_before_a_layer() {
    // "albedo" sorts before "R": the unprefixed set must still win.
    let img = decode(&one_part(vec![
        channel("albedo.R", 4.0),
        channel("albedo.G", 5.0),
        channel("albedo.B", 6.0),
        channel("R", 1.0),
        channel("G", 2.0),
        channel("B", 3.0),
    ]))
    .expect("decodes");
    assert_rgb(&img, 1.0, 2.0, 3.0);
}

#[test]
fn a_set_missing_a_channel_is_passed_over() {
    // "a.R" and "a.G" without "a.B": the next full set is read.
    let img =
        decode(&one_part(vec![channel("a.R", 7.0), channel("a.G", 8.0), channel("b.R", 1.0), channel("b.G", 2.0), channel("b.B", 3.0)]))
            .expect("decodes");
    assert_rgb(&img, 1.0, 2.0, 3.0);
}

#[test]
fn lower_case_names_are_read() {
    let img = decode(&one_part(vec![channel("r", 1.0), channel("g", 2.0), channel("b", 3.0)])).expect("decodes");
    assert_rgb(&img, 1.0, 2.0, 3.0);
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
    assert_rgb(&img, 1.0, 2.0, 3.0);
}

#[test]
fn luminance_alone_reads_as_grey() {
    let img = decode(&one_part(vec![channel("Y", 1.0), channel("A", 9.0)])).expect("decodes");
    assert_rgb(&img, 1.0, 1.0, 1.0);
}

#[test]
fn rgb_anywhere_comes_before_luminance() {
    let img = decode(&one_part(vec![channel("Y", 7.0), channel("beauty.R", 1.0), channel("beauty.G", 2.0), channel("beauty.B", 3.0)]))
        .expect("decodes");
    assert_rgb(&img, 1.0, 2.0, 3.0);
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

#[test]
fn a_luminance_chroma_image_reads_its_luminance_as_grey() {
    // Its chroma is not read (a warning says so); the luminance is not lost.
    let img = decode(&one_part(vec![channel("Y", 1.0), channel("RY", 7.0), channel("BY", 8.0)])).expect("decodes");
    assert_rgb(&img, 1.0, 1.0, 1.0);
}
