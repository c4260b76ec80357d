//! The plain unwrap: the baseline every estimate must beat.
//!
//! Every ball pixel of every view is reflected (no budget, no reliability):
//! each comparison cell (equirectangular `W_c x W_c / 2`) takes the plain mean
//! of the pixels whose reflected direction falls in it, and each empty cell
//! the value of the nearest non-empty cell (by direction).
//!
//! It bins on the comparison grid itself, which an estimate made without
//! that grid cannot do. [`plain_unwrap_offset`] measures what that is worth:
//! the same unwrap on a grid offset by a fraction of a cell, resampled onto
//! the comparison grid by exact area averaging (docs/results.md).
//! [`plain_unwrap_footprint`] measures what binning each pixel whole, by its
//! centre, is worth: on the same grid, each pixel's value spread over the
//! cells its footprint covers, as any estimate that lets a sample stand for
//! the light of its footprint does.

use crate::geom::{dir_to_equirect, equirect_to_dir, intersect_sphere, reflect64};
use crate::sampling::probe_bounds;
use crate::sphere::EquirectMap;
use crate::view::{RgbImage, ViewMeta};
use glam::{DVec3, Vec3};

/// The plain unwrap's data: per comparison cell (row-major, `width x
/// width / 2`), the sum of the ball pixels whose reflected direction falls
/// in it and how many they are.
#[derive(Debug, Clone)]
pub struct PlainCells {
    /// Cells across.
    pub width: usize,
    /// Cells down (`width / 2`, at least 1).
    pub height: usize,
    /// Sum of the pixels' linear radiance per cell (f64: a cell may hold
    /// thousands).
    pub sum: Vec<DVec3>,
    /// Pixels per cell ([`plain_cells`]; rays per cell where pixels are
    /// binned by footprint).
    pub count: Vec<u32>,
}

/// Bins every valid ball pixel of every view (finite, non-negative; views
/// whose image does not match their intrinsics are skipped) into the
/// comparison cell of its reflected direction.
#[must_use]
pub fn plain_cells(views: &[(&RgbImage, &ViewMeta)], width: usize) -> PlainCells {
    bin_cells(views, width, 0.0, 1)
}

/// Bins every valid ball pixel of every view (as [`plain_cells`]) on a grid
/// offset by `offset` cells in `u`, by `rays x rays` rays a pixel.
///
/// Grid: cell `c` of a row holds the directions with `u W + offset` in
/// `[c, c + 1)` (modulo `W`), so it spans `u W` in `[c - offset, c + 1 -
/// offset)`. `offset` must be in `[0, 1)`; 0 is the comparison grid.
///
/// Rays: ray `(s, t)` of pixel `(i, j)` goes through `(i + (s + 1/2) / n,
/// j + (t + 1/2) / n)`, `n = rays`, the points [`crate::capture`] averages;
/// each adds the pixel's value once to the cell of its direction (reflected
/// off the ball, or its own where it passes the ball's rim), so a cell's
/// mean weighs each pixel by how much of its footprint the cell holds.
/// `rays = 1` is the pixel's centre alone. A pixel counts when its centre's
/// ray meets the ball, whatever `rays`.
fn bin_cells(views: &[(&RgbImage, &ViewMeta)], width: usize, offset: f32, rays: usize) -> PlainCells {
    let height = (width / 2).max(1);
    let mut sum = vec![DVec3::ZERO; width * height];
    let mut count = vec![0u32; width * height];
    for (image, meta) in views {
        let k = meta.intrinsics;
        if image.width != k.width || image.height != k.height {
            continue;
        }
        let (x0, x1, y0, y1) = probe_bounds(meta);
        for j in y0..y1 {
            for i in x0..x1 {
                let centre = meta.ray_world(i as f64 + 0.5, j as f64 + 0.5);
                if intersect_sphere(meta.translation, centre, meta.probe_center, meta.probe_radius).is_none() {
                    continue;
                }
                let p = image.get(i, j);
                if !p.is_finite() || p.min_element() < 0.0 {
                    continue;
                }
                let mut add = |r: Vec3| {
                    let (u, v) = dir_to_equirect(r);
                    // u = 1 is the seam, u = 0: it wraps to cell 0.
                    let ci = ((u * width as f32 + offset) as usize) % width;
                    let cj = ((v * height as f32) as usize).min(height - 1);
                    sum[cj * width + ci] += p.as_dvec3();
                    count[cj * width + ci] += 1;
                };
                for t in 0..rays {
                    for s in 0..rays {
                        let x = i as f64 + (s as f64 + 0.5) / rays as f64;
                        let y = j as f64 + (t as f64 + 0.5) / rays as f64;
                        let d = meta.ray_world(x, y);
                        let r = match intersect_sphere(meta.translation, d, meta.probe_center, meta.probe_radius) {
                            Some(hit) => reflect64(d, hit.normal).normalize(),
                            None => d,
                        };
                        add(r.as_vec3());
                    }
                }
            }
        }
    }
    PlainCells { width, height, sum, count }
}

/// The plain unwrap of `views` at comparison width `width`.
#[must_use]
pub fn plain_unwrap(views: &[(&RgbImage, &ViewMeta)], width: usize) -> EquirectMap {
    plain_cells(views, width).into_map()
}

/// Why [`plain_unwrap_offset`] refused.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum OffsetError {
    /// The offset is not in `[0, 1)`.
    #[error("grid offset {0} is not in [0, 1) cells")]
    Offset(f32),
    /// The width is below 2 (a row needs two cells to straddle).
    #[error("comparison width {0} is below 2")]
    Width(usize),
}

/// The plain unwrap binned on a grid offset by `offset` cells in `u`
/// (cell `c` of a row holds the directions with `u W + offset` in
/// `[c, c + 1)`, modulo `W`), then resampled onto the comparison grid of
/// width `width`: comparison cell `c` spans `[c, c + 1)` in `u W`, which is
/// the part `1 - f` of offset cell `c` and the part `f` of offset cell
/// `c + 1` (`f = offset`), and the cells of a row have equal solid angle, so
/// its area average is exactly
///
/// `out[c] = (1 - f) offset[c] + f offset[c + 1]` (indices modulo `W`).
///
/// `offset = 0` is [`plain_unwrap`]. It stands for any estimate made without
/// the comparison grid: its data binned elsewhere, then reduced.
pub fn plain_unwrap_offset(views: &[(&RgbImage, &ViewMeta)], width: usize, offset: f32) -> Result<EquirectMap, OffsetError> {
    if !(0.0..1.0).contains(&offset) {
        return Err(OffsetError::Offset(offset));
    }
    if width < 2 {
        return Err(OffsetError::Width(width));
    }
    let binned = bin_cells(views, width, offset, 1).into_map();
    let mut out = binned.clone();
    for j in 0..binned.height {
        let row = &binned.pixels[j * width..(j + 1) * width];
        for c in 0..width {
            out.pixels[j * width + c] = row[c] * (1.0 - offset) + row[(c + 1) % width] * offset;
        }
    }
    Ok(out)
}

/// Why [`plain_unwrap_footprint`] refused.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum FootprintError {
    /// Rays a pixel side is not in `1..=MAX_FOOTPRINT_RAYS`.
    #[error("{0} rays a pixel side is not in 1 to {MAX_FOOTPRINT_RAYS}")]
    Rays(u32),
}

/// The most rays a pixel side [`plain_unwrap_footprint`] takes.
pub const MAX_FOOTPRINT_RAYS: u32 = 16;

/// The plain unwrap with each pixel spread over its footprint instead of
/// binned whole by its centre: pixel `p` adds its value to comparison cell
/// `C` with weight `k_C(p) / n²`, `k_C(p)` of its `n x n` rays (`n = rays`,
/// at the points [`crate::capture`] averages) pointing into `C`, and
///
/// `out[C] = sum_p k_C(p) L_p / sum_p k_C(p)`,
///
/// empty cells filled from the nearest as in [`plain_unwrap`]. Each pixel's
/// value is the mean of the light over its footprint, so this is the
/// footprint-faithful use of the same data on the same grid; `rays = 1` is
/// [`plain_unwrap`].
pub fn plain_unwrap_footprint(views: &[(&RgbImage, &ViewMeta)], width: usize, rays: u32) -> Result<EquirectMap, FootprintError> {
    if !(1..=MAX_FOOTPRINT_RAYS).contains(&rays) {
        return Err(FootprintError::Rays(rays));
    }
    Ok(bin_cells(views, width, 0.0, rays as usize).into_map())
}

impl PlainCells {
    /// The plain unwrap from these cells: each cell with pixels their mean,
    /// each empty cell the value of the nearest cell with pixels (by
    /// direction).
    #[must_use]
    pub fn into_map(self) -> EquirectMap {
        let PlainCells { width, height, sum, count } = self;
        let dirs: Vec<Vec3> = (0..width * height)
            .map(|c| equirect_to_dir(((c % width) as f32 + 0.5) / width as f32, ((c / width) as f32 + 0.5) / height as f32))
            .collect();
        let filled: Vec<usize> = (0..width * height).filter(|&c| count[c] > 0).collect();
        let mut pixels = vec![Vec3::ZERO; width * height];
        for c in 0..width * height {
            if count[c] > 0 {
                pixels[c] = (sum[c] / f64::from(count[c])).as_vec3();
            }
        }
        for c in 0..width * height {
            if count[c] > 0 {
                continue;
            }
            let mut best = f32::NEG_INFINITY;
            for &f in &filled {
                let dot = dirs[c].dot(dirs[f]);
                if dot > best {
                    best = dot;
                    pixels[c] = pixels[f];
                }
            }
        }
        EquirectMap { width, height, pixels }
    }
}
