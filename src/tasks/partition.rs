//! KD-tree partition of a container into box cells (spec `tasks.md` §6.5).

use rand::Rng;

/// Leaf cells `[min x, min y, min z, max x, max y, max z]` tiling `size` (container local frame,
/// origin at its min corner), depth-first, first child first. Root: (0.01, 0.01, 0) to
/// (sx − 0.01, sy − 0.01, sz); an axis splits while its extent exceeds 2·`min_dim`; siblings
/// are `margin` apart.
pub fn kd_partition<R: Rng>(
    rng: &mut R,
    size: [f64; 3],
    min_dim: f64,
    margin: f64,
) -> Vec<[f64; 6]> {
    let root = [0.01, 0.01, 0.0, size[0] - 0.01, size[1] - 0.01, size[2]];
    let mut leaves = Vec::new();
    split(rng, root, min_dim, margin, &mut leaves);
    leaves
}

fn split<R: Rng>(rng: &mut R, b: [f64; 6], m: f64, margin: f64, leaves: &mut Vec<[f64; 6]>) {
    let axes: Vec<usize> = (0..3).filter(|&k| b[3 + k] - b[k] > 2.0 * m).collect();
    if axes.is_empty() {
        leaves.push(b);
        return;
    }
    let axis = axes[rng.random_range(0..axes.len())];
    let extent = b[3 + axis] - b[axis];
    let cut = rng.random::<f64>() * (extent - 2.0 * m) + b[axis] + m;
    let mut first = b;
    first[3 + axis] = cut - margin / 2.0;
    let mut second = b;
    second[axis] = cut + margin / 2.0;
    split(rng, first, m, margin, leaves);
    split(rng, second, m, margin, leaves);
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn cells_tile_the_container_with_gaps() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let mut counts = Vec::new();
        for _ in 0..300 {
            let sx = rng.random_range(0.05..0.3);
            let sy = rng.random_range(0.05..0.3);
            let cells = kd_partition(&mut rng, [sx, sy, 0.05], 0.05, 0.01);
            counts.push(cells.len());
            for c in &cells {
                assert!(c[0] >= 0.01 - 1e-12 && c[3] <= sx - 0.01 + 1e-12);
                assert!(c[1] >= 0.01 - 1e-12 && c[4] <= sy - 0.01 + 1e-12);
                assert_eq!((c[2], c[5]), (0.0, 0.05), "z never splits");
                let (dx, dy) = (c[3] - c[0], c[4] - c[1]);
                assert!((0.03 - 1e-9..=0.1 + 1e-9).contains(&dx), "{dx}");
                assert!((0.03 - 1e-9..=0.1 + 1e-9).contains(&dy), "{dy}");
            }
            // No two cells overlap.
            for (i, a) in cells.iter().enumerate() {
                for b in &cells[i + 1..] {
                    let apart = a[3] <= b[0] + 1e-12
                        || b[3] <= a[0] + 1e-12
                        || a[4] <= b[1] + 1e-12
                        || b[4] <= a[1] + 1e-12;
                    assert!(apart);
                }
            }
        }
        let mean = counts.iter().sum::<usize>() as f64 / counts.len() as f64;
        // Appendix D: 1–19 boxes, mean ≈ 5.1.
        assert!(*counts.iter().min().unwrap() >= 1 && *counts.iter().max().unwrap() <= 19);
        assert!((4.0..6.5).contains(&mean), "mean {mean}");
    }
}
