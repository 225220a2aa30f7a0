//! A z-buffered triangle rasterizer for pinhole cameras: camera-frame triangles are clipped at
//! the near plane, projected with the intrinsics and filled pixel by pixel, the nearest surface
//! along the optical axis winning. A triangle may carry a mask (a test on its part-frame x, y,
//! interpolated perspective-correctly) so a flat outline with holes can be drawn as the
//! rectangle around it.
//!
//! Pixel (u, v) samples the ray through the continuous image point (u + sx, v + sy) of the
//! intrinsics ([`Pinhole::sample`]); depth is the camera-frame z of the surface hit (distance
//! along the optical axis).

/// Pinhole intrinsics and the sensor's depth range (metres).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pinhole {
    pub fx: f32,
    pub fy: f32,
    pub cx: f32,
    pub cy: f32,
    pub near: f32,
    pub far: f32,
    /// Where pixel (u, v)'s ray goes: through image point (u + sample[0], v + sample[1]).
    pub sample: [f32; 2],
}

/// A triangle corner: camera-frame position (metres; +z along the optical axis) and the
/// part-frame (x, y) a mask is tested at.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Vertex {
    pub p: [f32; 3],
    pub local: [f32; 2],
}

/// Colour and z-buffer of one image, row-major `[height][width]`. The buffer holds 1/z (0 = no
/// surface), which is affine in image coordinates over a triangle.
#[derive(Debug, Clone)]
pub struct Raster {
    width: usize,
    height: usize,
    cam: Pinhole,
    inv_z: Vec<f32>,
    color: Vec<u8>,
}

/// A projected corner: image coordinates, 1/z and the mask coordinates over z.
#[derive(Clone, Copy)]
struct Screen {
    x: f32,
    y: f32,
    w: f32,
    lw: [f32; 2],
}

impl Raster {
    /// An empty image (no surface anywhere: black, depth 0).
    pub fn new(width: usize, height: usize, cam: Pinhole) -> Self {
        Self {
            width,
            height,
            cam,
            inv_z: vec![0.0; width * height],
            color: vec![0; width * height * 3],
        }
    }

    /// The colour image (HWC RGB) and the depth image (metres along the optical axis; 0 where
    /// no surface was drawn).
    pub fn finish(self) -> (Vec<u8>, Vec<f32>) {
        let depth = self
            .inv_z
            .iter()
            .map(|&w| if w > 0.0 { 1.0 / w } else { 0.0 })
            .collect();
        (self.color, depth)
    }

    /// Draws a triangle of one colour. With `mask`, only the points whose interpolated
    /// part-frame (x, y) pass it are drawn.
    pub fn triangle(
        &mut self,
        tri: [Vertex; 3],
        color: [u8; 3],
        mask: Option<&dyn Fn(f32, f32) -> bool>,
    ) {
        let near = self.cam.near;
        if tri.iter().all(|v| v.p[2] >= near) {
            self.fill(tri, color, mask);
            return;
        }
        if tri.iter().all(|v| v.p[2] < near) {
            return;
        }
        // Sutherland–Hodgman against z = near: up to four corners, drawn as a fan.
        let mut poly: [Vertex; 4] = [tri[0]; 4];
        let mut n = 0;
        for i in 0..3 {
            let (a, b) = (tri[i], tri[(i + 1) % 3]);
            let (ia, ib) = (a.p[2] >= near, b.p[2] >= near);
            if ia {
                poly[n] = a;
                n += 1;
            }
            if ia != ib {
                let t = (near - a.p[2]) / (b.p[2] - a.p[2]);
                let lerp = |x: f32, y: f32| x + (y - x) * t;
                poly[n] = Vertex {
                    p: [lerp(a.p[0], b.p[0]), lerp(a.p[1], b.p[1]), near],
                    local: [lerp(a.local[0], b.local[0]), lerp(a.local[1], b.local[1])],
                };
                n += 1;
            }
        }
        for k in 1..n.saturating_sub(1) {
            self.fill([poly[0], poly[k], poly[k + 1]], color, mask);
        }
    }

    fn project(&self, v: Vertex) -> Screen {
        let w = 1.0 / v.p[2];
        Screen {
            x: self.cam.fx * v.p[0] * w + self.cam.cx,
            y: self.cam.fy * v.p[1] * w + self.cam.cy,
            w,
            lw: [v.local[0] * w, v.local[1] * w],
        }
    }

    /// Fills a triangle lying wholly beyond the near plane.
    fn fill(&mut self, tri: [Vertex; 3], color: [u8; 3], mask: Option<&dyn Fn(f32, f32) -> bool>) {
        let s = tri.map(|v| self.project(v));
        let area = (s[1].x - s[0].x) * (s[2].y - s[0].y) - (s[1].y - s[0].y) * (s[2].x - s[0].x);
        // Degenerate (or NaN) triangles cover nothing.
        if area.is_nan() || area.abs() <= 1e-12 {
            return;
        }
        let [ox, oy] = self.cam.sample;
        let (min_x, max_x) = min_max(s.map(|p| p.x));
        let (min_y, max_y) = min_max(s.map(|p| p.y));
        // Pixels whose sample point (u + off) lies in [min, max].
        let first = |lo: f32, off: f32| (lo - off).ceil().max(0.0);
        let last = |hi: f32, off: f32, n: usize| (hi - off).floor().min(n as f32 - 1.0);
        let (u0, u1) = (first(min_x, ox), last(max_x, ox, self.width));
        let (v0, v1) = (first(min_y, oy), last(max_y, oy, self.height));
        if u0 > u1 || v0 > v1 {
            return;
        }
        let (u0, u1, v0, v1) = (u0 as usize, u1 as usize, v0 as usize, v1 as usize);
        // Edge functions e_i(x, y) = a_i·x + b_i·y + c_i, positive inside, each the (scaled)
        // barycentric weight of the opposite corner.
        let inv_area = 1.0 / area;
        let edge = |p: Screen, q: Screen| {
            let a = (p.y - q.y) * inv_area;
            let b = (q.x - p.x) * inv_area;
            let c = (p.x * q.y - p.y * q.x) * inv_area;
            (a, b, c)
        };
        let e = [edge(s[1], s[2]), edge(s[2], s[0]), edge(s[0], s[1])];
        // Attributes as planes over the image: 1/z and the mask coordinates over z.
        let plane = |f: &dyn Fn(&Screen) -> f32| {
            let (a, b, c) = (0..3).fold((0.0, 0.0, 0.0), |(a, b, c), i| {
                let v = f(&s[i]);
                (a + e[i].0 * v, b + e[i].1 * v, c + e[i].2 * v)
            });
            (a, b, c)
        };
        let pw = plane(&|p| p.w);
        let (pl0, pl1) = if mask.is_some() {
            (plane(&|p| p.lw[0]), plane(&|p| p.lw[1]))
        } else {
            ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        };
        let w_far = 1.0 / self.cam.far;
        let eps = -1e-7f32;
        for v in v0..=v1 {
            let y = v as f32 + oy;
            let row = v * self.width;
            let at = |(a, b, c): (f32, f32, f32), x: f32| a * x + b * y + c;
            for u in u0..=u1 {
                let x = u as f32 + ox;
                if at(e[0], x) < eps || at(e[1], x) < eps || at(e[2], x) < eps {
                    continue;
                }
                let w = at(pw, x);
                let k = row + u;
                if w <= self.inv_z[k] || w < w_far {
                    continue;
                }
                if let Some(m) = mask {
                    if !m(at(pl0, x) / w, at(pl1, x) / w) {
                        continue;
                    }
                }
                self.inv_z[k] = w;
                self.color[3 * k..3 * k + 3].copy_from_slice(&color);
            }
        }
    }
}

fn min_max(v: [f32; 3]) -> (f32, f32) {
    (v[0].min(v[1]).min(v[2]), v[0].max(v[1]).max(v[2]))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cam() -> Pinhole {
        Pinhole {
            fx: 100.0,
            fy: 100.0,
            cx: 8.0,
            cy: 8.0,
            near: 0.01,
            far: 10.0,
            sample: [0.5, 0.5],
        }
    }

    fn v(x: f32, y: f32, z: f32) -> Vertex {
        Vertex {
            p: [x, y, z],
            local: [x, y],
        }
    }

    /// A square facing the camera at depth 2 covers the pixels whose centres project inside
    /// it; the nearer of two overlapping squares wins.
    #[test]
    fn fills_by_pixel_centres_and_keeps_the_nearest() {
        let mut r = Raster::new(16, 16, cam());
        // x, y in [−0.04, 0.04] at z = 2 → image [6, 10): pixels 6..=9.
        let quad = |r: &mut Raster, h: f32, z: f32, c: [u8; 3]| {
            r.triangle([v(-h, -h, z), v(h, -h, z), v(h, h, z)], c, None);
            r.triangle([v(-h, -h, z), v(h, h, z), v(-h, h, z)], c, None);
        };
        quad(&mut r, 0.04, 2.0, [9, 9, 9]);
        quad(&mut r, 0.01, 1.0, [5, 5, 5]);
        quad(&mut r, 0.5, 3.0, [1, 1, 1]);
        let (color, depth) = r.finish();
        let at = |u: usize, v: usize| {
            let (c, d) = (color[3 * (v * 16 + u)], depth[v * 16 + u]);
            // Depths as 1/(1/z): exact to a few ulps.
            (c, (d * 1e4).round() / 1e4)
        };
        assert_eq!(at(6, 6), (9, 2.0));
        assert_eq!(at(9, 6), (9, 2.0));
        // The small near square covers image [7, 9) → pixels 7 and 8.
        assert_eq!(at(7, 8), (5, 1.0));
        assert_eq!(at(8, 7), (5, 1.0));
        assert_eq!(at(5, 6), (1, 3.0));
        assert_eq!(at(10, 9), (1, 3.0));
    }

    /// Depth is interpolated in 1/z: a plane tilted away from the camera reads its true z at
    /// every pixel; a triangle crossing the near plane is clipped, not dropped.
    #[test]
    fn depth_is_perspective_correct_and_the_near_plane_clips() {
        let mut r = Raster::new(16, 16, cam());
        // The plane z = 1 + y (y from −1 to 1), as one big triangle pair.
        let p = |x: f32, y: f32| v(x, y, 1.0 + y);
        r.triangle([p(-1.0, -0.9), p(1.0, -0.9), p(1.0, 0.9)], [1; 3], None);
        r.triangle([p(-1.0, -0.9), p(1.0, 0.9), p(-1.0, 0.9)], [1; 3], None);
        let (_, depth) = r.finish();
        for vv in 0..16 {
            // The ray through row v: y/z = (v + ½ − cy)/fy, so z = 1 + y gives
            // z = 1 / (1 − (v + ½ − cy)/fy).
            let t = (vv as f32 + 0.5 - 8.0) / 100.0;
            let want = 1.0 / (1.0 - t);
            let got = depth[vv * 16 + 3];
            assert!((got - want).abs() < 1e-5, "row {vv}: {got} vs {want}");
        }
        // A floor 5 cm below the camera, running from 1 m in front of it to 1 m behind: the
        // part in front shows on the bottom rows (y/z ≥ 0.05 → rows from 13 on).
        let mut r = Raster::new(16, 16, cam());
        r.triangle(
            [v(-1.0, 0.05, 1.0), v(1.0, 0.05, 1.0), v(0.0, 0.05, -1.0)],
            [7; 3],
            None,
        );
        let (color, depth) = r.finish();
        for vv in 0..16 {
            let shown = color[3 * (vv * 16 + 8)] == 7;
            assert_eq!(shown, vv >= 13, "row {vv}");
            if shown {
                let want = 0.05 * 100.0 / (vv as f32 + 0.5 - 8.0);
                assert!((depth[vv * 16 + 8] - want).abs() < 1e-4, "row {vv}");
            }
        }
    }

    #[test]
    fn masks_cut_by_the_part_frame_coordinates() {
        let mut r = Raster::new(16, 16, cam());
        let h = 0.08;
        let z = 2.0;
        let keep_left = |x: f32, _y: f32| x < 0.0;
        r.triangle(
            [v(-h, -h, z), v(h, -h, z), v(h, h, z)],
            [3; 3],
            Some(&keep_left),
        );
        r.triangle(
            [v(-h, -h, z), v(h, h, z), v(-h, h, z)],
            [3; 3],
            Some(&keep_left),
        );
        let (color, depth) = r.finish();
        // Column 7's centre (7.5) projects to x = −0.01 m, column 8's (8.5) to +0.01 m.
        assert_eq!(color[3 * (8 * 16 + 7)], 3);
        assert_eq!(color[3 * (8 * 16 + 8)], 0);
        assert_eq!(depth[8 * 16 + 8], 0.0);
    }
}
