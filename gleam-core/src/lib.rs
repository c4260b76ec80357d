//! gleam-core: illumination estimation from a chrome-ball light probe.
//!
//! Sans-IO: no files, sockets, clock reads or async. Time comes in as an
//! argument (`now_ms`), stage timing through a [`clock::Clock`] the caller
//! passes; images and metadata come in as values.
//!
//! # Layout
//!
//! * [`geom`]: the conventions (equirectangular mapping, reflection, stable
//!   ray/sphere intersection, colour transfer).
//! * [`cubemap`]: cubemap faces, texel directions and solid angles.
//! * [`sphere`]: equirectangular maps and the [`sphere::SphereMap`] view.
//! * [`view`]: a view's image and metadata (parsing and validation).
//! * [`reliability`]: reliability models (the paper's and ours).
//! * [`sampling`]: pixels on the probe to radiance samples.
//! * [`declip`]: clipped light recovered from its halo, before sampling.
//! * [`deblur`]: the blur of pixel and reconstruction undone, before sampling.
//! * [`scene`]: scene-driven plans: compute only what the scene can show.
//! * [`store`]: the sample store (age, capacity, per source).
//! * [`compose`]: the reference and fast composers.
//! * [`sh`]: spherical harmonics and irradiance.
//! * [`light`]: the dominant light.
//! * [`estimate`]: compose + SH + light + quality factors.
//! * [`policy`]: Table 1 presets and custom policies.
//! * [`prefilter`]: GGX-prefiltered specular levels (split sum).
//! * [`metrics`]: ground-truth error.
//! * [`baseline`]: the plain unwrap.
//! * [`capture`]: synthetic capture of a mirror ball.
//! * [`rng`]: a deterministic random number generator.
//! * [`clock`]: stage timing with a caller's clock.

pub mod baseline;
pub mod capture;
pub mod clock;
pub mod compose;
pub mod cubemap;
pub mod deblur;
pub mod declip;
pub mod estimate;
pub mod geom;
pub mod light;
pub mod metrics;
pub mod policy;
pub mod prefilter;
pub mod reliability;
pub mod rng;
pub mod sampling;
pub mod scene;
pub mod sh;
pub mod sphere;
pub mod store;
pub mod view;

pub use glam;
