//! A banded edge index of a prism's outline, so the many point-in-outline tests of one render
//! look only at the edges near their row.

use crate::sim::{Outline, VisualPart, VisualShape};

/// The edges of a prism's loops bucketed by local y, for the many point-in-outline tests of one
/// render: a test looks only at the edges of its band, and gives exactly [`crate::sim::inside_loops`]'s
/// answer (the same test per edge; the parity of all loops' crossings is their even-odd XOR).
#[derive(Debug, Clone)]
pub struct OutlineIndex {
    y0: f32,
    /// Bands per metre of y.
    per_m: f32,
    bands: Vec<Vec<([f32; 2], [f32; 2])>>,
}

impl OutlineIndex {
    const BANDS: usize = 256;

    pub fn new(outer: &[[f32; 2]], holes: &[Outline]) -> Self {
        let loops = std::iter::once(outer).chain(holes.iter().map(|h| h.as_slice()));
        let (mut y0, mut y1) = (f32::MAX, f32::MIN);
        for p in outer.iter().chain(holes.iter().flatten()) {
            y0 = y0.min(p[1]);
            y1 = y1.max(p[1]);
        }
        let per_m = if y1 > y0 {
            Self::BANDS as f32 / (y1 - y0)
        } else {
            0.0
        };
        let mut index = Self {
            y0,
            per_m,
            bands: vec![Vec::new(); Self::BANDS],
        };
        for poly in loops {
            let n = poly.len();
            let mut j = n.wrapping_sub(1);
            for i in 0..n {
                let (a, b) = (poly[i], poly[j]);
                let (lo, hi) = (index.band(a[1].min(b[1])), index.band(a[1].max(b[1])));
                for band in &mut index.bands[lo..=hi] {
                    band.push((a, b));
                }
                j = i;
            }
        }
        index
    }

    /// The band of height y (clamped to the first and last).
    fn band(&self, y: f32) -> usize {
        let k = ((y - self.y0) * self.per_m).floor();
        if k.is_nan() || k < 0.0 {
            0
        } else {
            (k as usize).min(Self::BANDS - 1)
        }
    }

    /// Whether (x, y) is inside the outer loop and outside every hole.
    pub fn inside(&self, x: f32, y: f32) -> bool {
        let mut inside = false;
        for &(a, b) in &self.bands[self.band(y)] {
            if (a[1] > y) != (b[1] > y) {
                let xc = a[0] + (y - a[1]) * (b[0] - a[0]) / (b[1] - a[1]);
                if x < xc {
                    inside = !inside;
                }
            }
        }
        inside
    }
}

impl VisualPart {
    /// For a prism: its outline index and the height of its top face (in the part frame).
    pub fn prism_index(&self) -> Option<(OutlineIndex, f32)> {
        match &self.shape {
            VisualShape::Prism {
                outer,
                holes,
                z0,
                z1,
            } => Some((OutlineIndex::new(outer, holes), z0.max(*z1))),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::inside_loops;

    /// The banded index answers exactly as the plain even-odd test, on every kitting outline
    /// (as a piece and, with a hole cut in it, as a kit slot), on and around its edges.
    #[test]
    fn outline_index_agrees_with_the_plain_test() {
        let mut checked = 0;
        for k in crate::sim::KIT_OUTLINES.iter() {
            let mm = |l: &crate::sim::Loop| -> Outline {
                l.vertices()
                    .iter()
                    .map(|p| [(p[0] * 1e-3) as f32, (p[1] * 1e-3) as f32])
                    .collect()
            };
            let outer = mm(&k.outer);
            // With its own hole, or (as a kit slot would be) with a smaller copy cut out.
            let holes: Vec<Outline> = match &k.hole {
                Some(h) => vec![mm(h)],
                None => vec![outer.iter().map(|p| [p[0] * 0.5, p[1] * 0.5]).collect()],
            };
            let ix = OutlineIndex::new(&outer, &holes);
            for i in 0..4000u32 {
                // A low-discrepancy spread over a box a little larger than the outline, plus the
                // vertices themselves.
                let (u, v) = ((i as f32 * 0.618_034) % 1.0, (i as f32 * 0.754_878) % 1.0);
                let (x, y) = (-0.06 + 0.12 * u, -0.06 + 0.12 * v);
                assert_eq!(
                    ix.inside(x, y),
                    inside_loops(&outer, &holes, x, y),
                    "{x} {y}"
                );
                checked += 1;
            }
            for p in outer.iter().chain(holes.iter().flatten()) {
                assert_eq!(
                    ix.inside(p[0], p[1]),
                    inside_loops(&outer, &holes, p[0], p[1])
                );
            }
        }
        assert!(checked > 0);
    }
}
