//! The original's SE(2) training augmentation (spec `tasks.md` §15.1): a random planar rigid
//! transform of the whole input about the image centre, applied to the image (bilinear, zero
//! fill) and to the pick and place pixels; rotation labels are left alone.

use crate::vocab::Pixel;
use rand::Rng;

/// A planar rigid transform on (column, row) coordinates: rotation `theta` (radians) about
/// `pivot` followed by the translation `(tx, ty)` (columns, rows).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Se2 {
    pub theta: f64,
    pub tx: f64,
    pub ty: f64,
    /// (column, row).
    pub pivot: (f64, f64),
}

/// Redraws before giving up and keeping the sample untransformed.
const MAX_DRAWS: usize = 1000;

impl Se2 {
    pub fn identity(h: usize, w: usize) -> Self {
        Self {
            theta: 0.0,
            tx: 0.0,
            ty: 0.0,
            pivot: (w as f64 / 2.0, h as f64 / 2.0),
        }
    }

    /// θ ~ N(0, 2π/6), (tx, ty) ~ N(0, min(h, w)/6) each, pivot at the centre (w/2, h/2).
    pub fn random(rng: &mut impl Rng, h: usize, w: usize) -> Self {
        let sigma_t = h.min(w) as f64 / 6.0;
        Self {
            theta: normal(rng) * std::f64::consts::TAU / 6.0,
            tx: normal(rng) * sigma_t,
            ty: normal(rng) * sigma_t,
            pivot: (w as f64 / 2.0, h as f64 / 2.0),
        }
    }

    /// `translate(+pivot) · [R(θ) | t] · translate(−pivot)` applied to (column, row).
    pub fn apply(&self, col: f64, row: f64) -> (f64, f64) {
        let (s, c) = self.theta.sin_cos();
        let (x, y) = (col - self.pivot.0, row - self.pivot.1);
        (
            c * x - s * y + self.tx + self.pivot.0,
            s * x + c * y + self.ty + self.pivot.1,
        )
    }

    /// The inverse map (destination → source).
    pub fn invert(&self, col: f64, row: f64) -> (f64, f64) {
        let (s, c) = self.theta.sin_cos();
        let (x, y) = (col - self.tx - self.pivot.0, row - self.ty - self.pivot.1);
        (c * x + s * y + self.pivot.0, -s * x + c * y + self.pivot.1)
    }

    /// The pixel's image under the transform, rounded; `None` when it (rounded or not) leaves
    /// the `h × w` image.
    pub fn map_pixel(&self, p: Pixel, h: usize, w: usize) -> Option<Pixel> {
        let (c, r) = self.apply(p.col as f64, p.row as f64);
        let (cr, rr) = (c.round(), r.round());
        let inside = |v: f64, n: usize| v >= 0.0 && v < n as f64;
        (inside(c, w) && inside(r, h) && inside(cr, w) && inside(rr, h))
            .then(|| Pixel::new(rr as usize, cr as usize))
    }

    /// Warps an HWC image (`h·w·c` values) bilinearly, zero outside (OpenCV `warpAffine`,
    /// INTER_LINEAR, constant border 0).
    pub fn warp_hwc(&self, img: &[f32], h: usize, w: usize, c: usize) -> Vec<f32> {
        let mut out = vec![0f32; h * w * c];
        for row in 0..h {
            for col in 0..w {
                let (sx, sy) = self.invert(col as f64, row as f64);
                let (x0, y0) = (sx.floor(), sy.floor());
                let (fx, fy) = ((sx - x0) as f32, (sy - y0) as f32);
                let dst = &mut out[(row * w + col) * c..(row * w + col + 1) * c];
                for (dy, wy) in [(0.0, 1.0 - fy), (1.0, fy)] {
                    for (dx, wx) in [(0.0, 1.0 - fx), (1.0, fx)] {
                        let (x, y) = (x0 + dx, y0 + dy);
                        let wt = wx * wy;
                        if wt == 0.0 || x < 0.0 || y < 0.0 || x >= w as f64 || y >= h as f64 {
                            continue;
                        }
                        let src = &img[(y as usize * w + x as usize) * c..][..c];
                        for (d, s) in dst.iter_mut().zip(src) {
                            *d += wt * s;
                        }
                    }
                }
            }
        }
        out
    }
}

/// Draws transforms until every pixel stays inside the image (as the original does); after
/// [`MAX_DRAWS`] failures the identity. Returns the transform and the mapped pixels.
pub fn random_transform(
    rng: &mut impl Rng,
    pixels: &[Pixel],
    h: usize,
    w: usize,
) -> (Se2, Vec<Pixel>) {
    for _ in 0..MAX_DRAWS {
        let t = Se2::random(rng, h, w);
        let mapped: Option<Vec<Pixel>> = pixels.iter().map(|&p| t.map_pixel(p, h, w)).collect();
        if let Some(m) = mapped {
            return (t, m);
        }
    }
    (Se2::identity(h, w), pixels.to_vec())
}

/// A standard normal sample (Box–Muller).
fn normal(rng: &mut impl Rng) -> f64 {
    let u1: f64 = rng.random_range(f64::EPSILON..1.0);
    let u2: f64 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn a_bright_pixel_moves_where_its_label_goes() {
        let (h, w, c) = (40, 24, 2);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for _ in 0..20 {
            let p = Pixel::new(rng.random_range(5..35), rng.random_range(5..19));
            let mut img = vec![0f32; h * w * c];
            img[(p.row * w + p.col) * c] = 1.0;
            let (t, mapped) = random_transform(&mut rng, &[p], h, w);
            let out = t.warp_hwc(&img, h, w, c);
            let q = mapped[0];
            // The warped blob's brightest cell is the mapped label (or its neighbour, by rounding).
            let best = (0..h * w)
                .max_by(|&a, &b| out[a * c].total_cmp(&out[b * c]))
                .unwrap();
            let (br, bc) = (best / w, best % w);
            assert!(
                br.abs_diff(q.row) <= 1 && bc.abs_diff(q.col) <= 1,
                "{p:?} → {q:?}, peak at ({br},{bc})"
            );
            assert!(out.iter().skip(1).step_by(c).all(|&v| v == 0.0));
        }
    }

    #[test]
    fn inverse_undoes_apply_and_identity_keeps_the_image() {
        let t = Se2 {
            theta: 0.7,
            tx: 3.0,
            ty: -5.0,
            pivot: (80.0, 160.0),
        };
        let (x, y) = t.apply(12.0, 200.0);
        let (a, b) = t.invert(x, y);
        assert!((a - 12.0).abs() < 1e-9 && (b - 200.0).abs() < 1e-9);
        let img: Vec<f32> = (0..6 * 4 * 3).map(|i| i as f32).collect();
        assert_eq!(Se2::identity(6, 4).warp_hwc(&img, 6, 4, 3), img);
        // A quarter turn about the centre maps (col 2, row 3) → pivot + R·(0, 0).
        let q = Se2 {
            theta: std::f64::consts::FRAC_PI_2,
            tx: 0.0,
            ty: 0.0,
            pivot: (2.0, 3.0),
        };
        assert_eq!(q.map_pixel(Pixel::new(3, 3), 6, 4), Some(Pixel::new(4, 2)));
    }
}
