//! The plain unwrap: the baseline every estimate must beat.
//!
//! Every ball pixel of every view is reflected (no budget, no reliability):
//! each comparison cell (equirectangular `W_c x W_c / 2`) takes the plain mean
//! of the pixels whose reflected direction falls in it, and each empty cell
//! the value of the nearest non-empty cell (by direction).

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
    /// Pixels per cell.
    pub count: Vec<u32>,
}

/// Bins every valid ball pixel of every view (finite, non-negative; views
/// whose image does not match their intrinsics are skipped) into the
/// comparison cell of its reflected direction.
#[must_use]
pub fn plain_cells(views: &[(&RgbImage, &ViewMeta)], width: usize) -> PlainCells {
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
                let d = meta.ray_world(i as f64 + 0.5, j as f64 + 0.5);
                let Some(hit) = intersect_sphere(meta.translation, d, meta.probe_center, meta.probe_radius) else {
                    continue;
                };
                let p = image.get(i, j);
                if !p.is_finite() || p.min_element() < 0.0 {
                    continue;
                }
                let r = reflect64(d, hit.normal).normalize().as_vec3();
                let (u, v) = dir_to_equirect(r);
                let ci = ((u * width as f32) as usize).min(width - 1);
                let cj = ((v * height as f32) as usize).min(height - 1);
                sum[cj * width + ci] += p.as_dvec3();
                count[cj * width + ci] += 1;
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
