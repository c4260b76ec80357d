//! Cubemaps in the OpenGL / Vulkan / KTX convention.
//!
//! Faces in the order `+X, -X, +Y, -Y, +Z, -Z`. Texel `(i, j)` of a face of
//! resolution `R` (column `i`, row `j`, row 0 at the top) has its centre at
//! `s = (i + 0.5) / R`, `t = (j + 0.5) / R`; with `sc = 2 s - 1`,
//! `tc = 2 t - 1` its (unnormalised) direction is
//!
//! | face | direction |
//! |---|---|
//! | +X | `( 1, -tc, -sc)` |
//! | -X | `(-1, -tc,  sc)` |
//! | +Y | `( sc,  1,  tc)` |
//! | -Y | `( sc, -1, -tc)` |
//! | +Z | `( sc, -tc,  1)` |
//! | -Z | `(-sc, -tc, -1)` |
//!
//! Texel solid angle (exact, from the corners `(x0, y0)`, `(x1, y1)` of the
//! texel in face coordinates `[-1, 1]²`):
//! `Omega = A(x0, y0) - A(x0, y1) - A(x1, y0) + A(x1, y1)`,
//! `A(x, y) = atan2(x y, sqrt(x² + y² + 1))`.

use glam::Vec3;

/// One cube face, in storage order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
pub enum Face {
    /// +X
    PosX = 0,
    /// -X
    NegX = 1,
    /// +Y (up)
    PosY = 2,
    /// -Y (down)
    NegY = 3,
    /// +Z
    PosZ = 4,
    /// -Z
    NegZ = 5,
}

impl Face {
    /// All faces in storage order.
    pub const ALL: [Face; 6] = [Face::PosX, Face::NegX, Face::PosY, Face::NegY, Face::PosZ, Face::NegZ];

    /// Face from its storage index `0..6`.
    #[must_use]
    pub fn from_index(i: usize) -> Option<Face> {
        Face::ALL.get(i).copied()
    }

    /// Direction (not normalised; its major coordinate is `±1`) of face
    /// coordinates `sc, tc` in `[-1, 1]` (values outside extend the face plane).
    #[must_use]
    pub fn point(self, sc: f32, tc: f32) -> Vec3 {
        match self {
            Face::PosX => Vec3::new(1.0, -tc, -sc),
            Face::NegX => Vec3::new(-1.0, -tc, sc),
            Face::PosY => Vec3::new(sc, 1.0, tc),
            Face::NegY => Vec3::new(sc, -1.0, -tc),
            Face::PosZ => Vec3::new(sc, -tc, 1.0),
            Face::NegZ => Vec3::new(-sc, -tc, -1.0),
        }
    }

    /// Face coordinates `(sc, tc)` of a point `p` on this face's plane
    /// (its major coordinate `±1`); the inverse of [`Face::point`].
    #[must_use]
    pub fn coords_on_plane(self, p: Vec3) -> (f32, f32) {
        match self {
            Face::PosX => (-p.z, -p.y),
            Face::NegX => (p.z, -p.y),
            Face::PosY => (p.x, p.z),
            Face::NegY => (p.x, -p.z),
            Face::PosZ => (p.x, -p.y),
            Face::NegZ => (-p.x, -p.y),
        }
    }

    /// The axis (0 = x, 1 = y, 2 = z) and sign of this face's outward normal.
    #[must_use]
    pub fn axis_sign(self) -> (usize, f32) {
        match self {
            Face::PosX => (0, 1.0),
            Face::NegX => (0, -1.0),
            Face::PosY => (1, 1.0),
            Face::NegY => (1, -1.0),
            Face::PosZ => (2, 1.0),
            Face::NegZ => (2, -1.0),
        }
    }
}

/// Which face a direction falls on, and its face coordinates `(sc, tc)` in
/// `[-1, 1]`. Ties between faces go to the lower axis (x before y before z).
/// Returns `None` for the zero vector or non-finite input.
#[must_use]
#[inline]
pub fn try_dir_to_face(d: Vec3) -> Option<(Face, f32, f32)> {
    try_dir_to_face_point(d).map(|(face, sc, tc, _)| (face, sc, tc))
}

/// [`try_dir_to_face`], and the direction's point on the cube surface,
/// `p = d / max |d_k|` (bit for bit `face.point(sc, tc)`: its major
/// coordinate is exactly `±1` and the others are within `[-1, 1]`, so
/// neither clamping nor the sign flips change them).
///
/// The face coordinates come from tables indexed by face, not from a match
/// on it. Composers place every sample of every composition, and which face
/// a sample falls on is unpredictable in the stratified order. Measured at
/// stop 32 on SV compositions, with the matches
/// ([`Face::coords_on_plane`], [`Face::point`]): a fifth of the mispredicted
/// branches (callgrind's branch simulator: 54 000 a composition against
/// 42 900 without them) and 3.5 % of the time. The ties and the arithmetic
/// are [`Face::coords_on_plane`]'s (test
/// `branchless_placing_matches_the_faces`).
#[must_use]
#[inline]
pub(crate) fn try_dir_to_face_point(d: Vec3) -> Option<(Face, f32, f32, Vec3)> {
    // Per face: the axis and sign of `sc` and of `tc` (`coords_on_plane`).
    const S_AXIS: [usize; 6] = [2, 2, 0, 0, 0, 0];
    const S_SIGN: [f32; 6] = [-1.0, 1.0, 1.0, 1.0, 1.0, -1.0];
    const T_AXIS: [usize; 6] = [1, 1, 2, 2, 1, 1];
    const T_SIGN: [f32; 6] = [-1.0, -1.0, 1.0, -1.0, -1.0, -1.0];
    if !d.is_finite() {
        return None;
    }
    let a = d.abs();
    // Ties go to the lower axis (x before y before z).
    let axis = if (a.x >= a.y) & (a.x >= a.z) {
        0
    } else if a.y >= a.z {
        1
    } else {
        2
    };
    let ma = a.to_array()[axis];
    if ma <= 0.0 {
        return None;
    }
    // `d_k >= 0` takes the positive face (so does -0).
    let f = 2 * axis + usize::from(d.to_array()[axis] < 0.0);
    let p = d / ma;
    let pa = p.to_array();
    let sc = (S_SIGN[f] * pa[S_AXIS[f]]).clamp(-1.0, 1.0);
    let tc = (T_SIGN[f] * pa[T_AXIS[f]]).clamp(-1.0, 1.0);
    Some((Face::ALL[f], sc, tc, p))
}

/// The projection of a direction onto the cube surface `max |p_k| = 1`.
/// `d` must be non-zero and finite.
#[must_use]
pub fn cube_point(d: Vec3) -> Vec3 {
    d / d.abs().max_element()
}

fn area_element(x: f64, y: f64) -> f64 {
    (x * y).atan2((x * x + y * y + 1.0).sqrt())
}

/// Solid angle of texel `(i, j)` of a face of resolution `res` (see the module docs).
#[must_use]
pub fn texel_solid_angle(i: usize, j: usize, res: usize) -> f64 {
    let r = res as f64;
    let x0 = 2.0 * i as f64 / r - 1.0;
    let x1 = 2.0 * (i + 1) as f64 / r - 1.0;
    let y0 = 2.0 * j as f64 / r - 1.0;
    let y1 = 2.0 * (j + 1) as f64 / r - 1.0;
    area_element(x0, y0) - area_element(x0, y1) - area_element(x1, y0) + area_element(x1, y1)
}

/// Per-resolution tables shared by every cubemap of that resolution: texel
/// solid angles (equal on all six faces) and unit texel directions.
#[derive(Debug, Clone)]
pub struct CubeGeometry {
    /// Face resolution in texels.
    pub res: usize,
    /// Solid angle of texel `j * res + i` of any face, steradians.
    pub solid_angle: Vec<f32>,
    /// Unit direction of texel `face * res² + j * res + i`.
    pub dirs: Vec<Vec3>,
    /// Cube-surface point (major coordinate ±1) of each texel, same indexing.
    pub cube_points: Vec<Vec3>,
}

impl CubeGeometry {
    /// Builds the tables for faces of `res` texels; `res` must be at least 1.
    #[must_use]
    pub fn new(res: usize) -> CubeGeometry {
        let res = res.max(1);
        let mut solid_angle = Vec::with_capacity(res * res);
        for j in 0..res {
            for i in 0..res {
                solid_angle.push(texel_solid_angle(i, j, res) as f32);
            }
        }
        let mut dirs = Vec::with_capacity(6 * res * res);
        let mut cube_points = Vec::with_capacity(6 * res * res);
        for face in Face::ALL {
            for j in 0..res {
                for i in 0..res {
                    let (sc, tc) = texel_centre_coords(i, j, res);
                    let p = face.point(sc, tc);
                    cube_points.push(p);
                    dirs.push(p.normalize());
                }
            }
        }
        CubeGeometry { res, solid_angle, dirs, cube_points }
    }

    /// Number of texels over all faces.
    #[must_use]
    pub fn len(&self) -> usize {
        6 * self.res * self.res
    }

    /// Always false: a cubemap has at least six texels.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        false
    }

    /// Solid angle of texel index `k` (over all faces).
    #[must_use]
    pub fn solid_angle_of(&self, k: usize) -> f32 {
        self.solid_angle[k % (self.res * self.res)]
    }
}

/// [`texel_solid_angle`] of every texel of one face of `res` texels, row by
/// row (index `j res + i`), in f64: the table the energy sums of the log
/// blend and the geometric fill weigh texels by.
#[must_use]
pub fn face_solid_angles(res: usize) -> Vec<f64> {
    (0..res * res).map(|k| texel_solid_angle(k % res, k / res, res)).collect()
}

/// Face coordinates of the centre of texel `(i, j)`.
#[must_use]
pub fn texel_centre_coords(i: usize, j: usize, res: usize) -> (f32, f32) {
    let r = res as f32;
    (2.0 * (i as f32 + 0.5) / r - 1.0, 2.0 * (j as f32 + 0.5) / r - 1.0)
}

/// A cubemap of linear RGB radiance (W sr⁻¹ m⁻² in relative units), f32.
#[derive(Debug, Clone, PartialEq)]
pub struct Cubemap {
    /// Face resolution in texels.
    pub res: usize,
    /// Texel `face * res² + j * res + i`, faces in storage order.
    pub texels: Vec<Vec3>,
}

impl Cubemap {
    /// A cubemap of `res`-texel faces filled with `value`.
    #[must_use]
    pub fn filled(res: usize, value: Vec3) -> Cubemap {
        Cubemap { res, texels: vec![value; 6 * res * res] }
    }

    /// Index of texel `(face, i, j)`.
    #[must_use]
    pub fn index(&self, face: Face, i: usize, j: usize) -> usize {
        (face as usize * self.res + j) * self.res + i
    }

    /// Bilinear lookup of the radiance towards `d` (within the face that `d`
    /// falls on; coordinates clamp at face edges). `d` need not be normalised
    /// but must be non-zero; zero or non-finite `d` gives black.
    #[must_use]
    pub fn sample(&self, d: Vec3) -> Vec3 {
        let Some((face, sc, tc)) = try_dir_to_face(d) else {
            return Vec3::ZERO;
        };
        let r = self.res as f32;
        let x = ((sc + 1.0) * 0.5 * r - 0.5).clamp(0.0, r - 1.0);
        let y = ((tc + 1.0) * 0.5 * r - 0.5).clamp(0.0, r - 1.0);
        let x0 = x.floor() as usize;
        let y0 = y.floor() as usize;
        let x1 = (x0 + 1).min(self.res - 1);
        let y1 = (y0 + 1).min(self.res - 1);
        let fx = x - x0 as f32;
        let fy = y - y0 as f32;
        let t = |i, j| self.texels[self.index(face, i, j)];
        let top = t(x0, y0) * (1.0 - fx) + t(x1, y0) * fx;
        let bot = t(x0, y1) * (1.0 - fx) + t(x1, y1) * fx;
        top * (1.0 - fy) + bot * fy
    }

    /// Nearest texel lookup towards `d` (black for zero or non-finite `d`).
    #[must_use]
    pub fn sample_nearest(&self, d: Vec3) -> Vec3 {
        match try_dir_to_face(d) {
            Some((face, sc, tc)) => {
                let (i, j) = face_texel(sc, tc, self.res);
                self.texels[self.index(face, i, j)]
            }
            None => Vec3::ZERO,
        }
    }
}

/// Texel containing face coordinates `(sc, tc)` (clamped to the face).
#[must_use]
pub fn face_texel(sc: f32, tc: f32, res: usize) -> (usize, usize) {
    let r = res as f32;
    let i = (((sc + 1.0) * 0.5 * r) as usize).min(res - 1);
    let j = (((tc + 1.0) * 0.5 * r) as usize).min(res - 1);
    (i, j)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    /// The face rule written with branches, as `try_dir_to_face` was before
    /// stop 32: the oracle of the branchless one.
    fn by_matches(d: Vec3) -> Option<(Face, f32, f32, Vec3)> {
        let a = d.abs();
        if !d.is_finite() {
            return None;
        }
        let (face, ma) = if a.x >= a.y && a.x >= a.z {
            (if d.x >= 0.0 { Face::PosX } else { Face::NegX }, a.x)
        } else if a.y >= a.z {
            (if d.y >= 0.0 { Face::PosY } else { Face::NegY }, a.y)
        } else {
            (if d.z >= 0.0 { Face::PosZ } else { Face::NegZ }, a.z)
        };
        if ma <= 0.0 {
            return None;
        }
        let (sc, tc) = face.coords_on_plane(d / ma);
        let (sc, tc) = (sc.clamp(-1.0, 1.0), tc.clamp(-1.0, 1.0));
        Some((face, sc, tc, face.point(sc, tc)))
    }

    /// Bit for bit, signs of zero included.
    fn same(a: Option<(Face, f32, f32, Vec3)>, b: Option<(Face, f32, f32, Vec3)>) -> bool {
        let bits = |(f, s, t, p): (Face, f32, f32, Vec3)| (f, s.to_bits(), t.to_bits(), p.to_array().map(f32::to_bits));
        a.map(bits) == b.map(bits)
    }

    #[test]
    fn branchless_placing_matches_the_faces() {
        // Axes, ties between two and three axes, signed zeros, the zero
        // vector and non-finite input.
        let mut cases = vec![Vec3::ZERO, Vec3::new(-0.0, 0.0, -0.0), Vec3::NAN, Vec3::new(1.0, f32::INFINITY, 0.0)];
        for x in [-1.0f32, -0.5, -0.0, 0.0, 0.5, 1.0] {
            for y in [-1.0f32, -0.5, -0.0, 0.0, 0.5, 1.0] {
                for z in [-1.0f32, -0.5, -0.0, 0.0, 0.5, 1.0] {
                    cases.push(Vec3::new(x, y, z));
                }
            }
        }
        for d in cases {
            assert!(same(try_dir_to_face_point(d), by_matches(d)), "{d:?}: {:?} against {:?}", try_dir_to_face_point(d), by_matches(d));
        }
    }

    proptest! {
        #[test]
        fn branchless_placing_matches_the_faces_anywhere(x in -2.0f32..2.0, y in -2.0f32..2.0, z in -2.0f32..2.0) {
            let d = Vec3::new(x, y, z);
            prop_assert!(same(try_dir_to_face_point(d), by_matches(d)), "{:?}: {:?} against {:?}", d, try_dir_to_face_point(d), by_matches(d));
        }
    }
}
