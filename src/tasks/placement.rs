//! Random collision-free poses and random sizes for scene generation (spec `tasks.md` §6.1, §6.2).

use crate::render::WorldView;
use crate::sim::World;
use crate::vocab::Pose;
use crate::vocab::{pixel_to_world, Pixel, OBS_H, OBS_W, PIXEL_SIZE};
use rand::Rng;

/// Each dimension uniform in `[min, max)` (equal bounds give that value).
pub fn random_size<R: Rng>(rng: &mut R, min: [f64; 3], max: [f64; 3]) -> [f64; 3] {
    let mut out = [0.0; 3];
    for k in 0..3 {
        out[k] = if max[k] > min[k] {
            rng.random_range(min[k]..max[k])
        } else {
            min[k]
        };
    }
    out
}

/// Cells (row-major `OBS_H × OBS_W`) where an object of footprint (sx, sy) may be centred:
/// not covered by any object, not on the map border, and at least half the eroding kernel
/// (side round(√(sx²+sy²)/pixel)) away from both (§6.1).
pub fn free_mask(world: &World, footprint: [f64; 3]) -> Vec<bool> {
    let seg = world.segmentation();
    let mut free: Vec<bool> = seg.iter().map(|s| s.is_none()).collect();
    for c in 0..OBS_W {
        free[c] = false;
        free[(OBS_H - 1) * OBS_W + c] = false;
    }
    for r in 0..OBS_H {
        free[r * OBS_W] = false;
        free[r * OBS_W + OBS_W - 1] = false;
    }
    let diag = (footprint[0] * footprint[0] + footprint[1] * footprint[1]).sqrt();
    let kernel = (diag / PIXEL_SIZE).round() as usize;
    erode(&free, OBS_H, OBS_W, kernel)
}

/// Binary erosion with a k×k square (OpenCV's anchor k/2; outside the map counts as free).
fn erode(free: &[bool], h: usize, w: usize, k: usize) -> Vec<bool> {
    if k <= 1 {
        return free.to_vec();
    }
    // Summed-area table of blocked cells.
    let mut sat = vec![0u32; (h + 1) * (w + 1)];
    for r in 0..h {
        for c in 0..w {
            let b = u32::from(!free[r * w + c]);
            sat[(r + 1) * (w + 1) + c + 1] =
                b + sat[r * (w + 1) + c + 1] + sat[(r + 1) * (w + 1) + c] - sat[r * (w + 1) + c];
        }
    }
    let a = k / 2;
    let mut out = vec![false; h * w];
    for r in 0..h {
        let r0 = r.saturating_sub(a);
        let r1 = (r + k - a).min(h); // exclusive
        for c in 0..w {
            let c0 = c.saturating_sub(a);
            let c1 = (c + k - a).min(w);
            let blocked = sat[r1 * (w + 1) + c1] + sat[r0 * (w + 1) + c0]
                - sat[r0 * (w + 1) + c1]
                - sat[r1 * (w + 1) + c0];
            out[r * w + c] = blocked == 0;
        }
    }
    out
}

/// A uniformly random free cell for the footprint, as a pose at z = sz/2 with yaw ~ U[0, 2π);
/// `None` when nothing is free (§6.1).
pub fn random_pose<R: Rng>(world: &World, footprint: [f64; 3], rng: &mut R) -> Option<Pose> {
    let free = free_mask(world, footprint);
    let cells: Vec<usize> = free
        .iter()
        .enumerate()
        .filter(|(_, f)| **f)
        .map(|(i, _)| i)
        .collect();
    if cells.is_empty() {
        return None;
    }
    let i = cells[rng.random_range(0..cells.len())];
    let (x, y) = pixel_to_world(Pixel::new(i / OBS_W, i % OBS_W));
    let yaw = rng.random::<f64>() * 2.0 * std::f64::consts::PI;
    Some(Pose::from_yaw([x, y, footprint[2] / 2.0], yaw))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn erosion_keeps_half_a_kernel_from_blocked_cells() {
        let (h, w) = (20, 20);
        let mut free = vec![true; h * w];
        free[10 * w + 10] = false;
        // k = 4, anchor 2: a cell is blocked when a blocked cell lies in rows/cols [r-2, r+1],
        // i.e. the blocked cell at 10 blocks rows and columns 9..=12.
        let out = erode(&free, h, w, 4);
        assert!(!out[10 * w + 10]);
        assert!(!out[9 * w + 10] && !out[12 * w + 10] && !out[10 * w + 12] && !out[9 * w + 9]);
        assert!(out[8 * w + 10] && out[13 * w + 10] && out[10 * w + 8] && out[10 * w + 13]);
        assert_eq!(out.iter().filter(|f| !**f).count(), 16);
    }

    #[test]
    fn random_size_stays_in_range() {
        use rand::SeedableRng;
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for _ in 0..100 {
            let s = random_size(&mut rng, [0.05, 0.05, 0.05], [0.3, 0.3, 0.05]);
            assert!(s[0] >= 0.05 && s[0] < 0.3 && s[1] >= 0.05 && s[1] < 0.3 && s[2] == 0.05);
        }
    }
}
