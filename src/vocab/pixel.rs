//! Pixel ↔ world conventions of the heightmap (spec `tasks.md` §3.4).

use serde::{Deserialize, Serialize};

/// Rows of the heightmap (world y from −0.5 to 0.5).
pub const OBS_H: usize = 320;
/// Columns of the heightmap (world x from 0.25 to 0.75).
pub const OBS_W: usize = 160;
/// Edge of one heightmap cell in metres.
pub const PIXEL_SIZE: f64 = 0.003125;
/// Observation bounds `[[x_min, x_max], [y_min, y_max], [z_min, z_max]]` in metres.
pub const BOUNDS: [[f64; 2]; 3] = [[0.25, 0.75], [-0.5, 0.5], [0.0, 0.28]];

/// A heightmap cell, `(row, col)` = `(u, v)`: row follows world y, column follows world x.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Pixel {
    pub row: usize,
    pub col: usize,
}

impl Pixel {
    pub fn new(row: usize, col: usize) -> Self {
        Self { row, col }
    }
}

/// Pixel → world (x, y): the cell's lower corner, no half-pixel offset (spec §3.4).
pub fn pixel_to_world(p: Pixel) -> (f64, f64) {
    (
        BOUNDS[0][0] + p.col as f64 * PIXEL_SIZE,
        BOUNDS[1][0] + p.row as f64 * PIXEL_SIZE,
    )
}

/// World (x, y) → pixel by rounding (spec §3.4), clipped into the map.
pub fn world_to_pixel(x: f64, y: f64) -> Pixel {
    let row = ((y - BOUNDS[1][0]) / PIXEL_SIZE).round();
    let col = ((x - BOUNDS[0][0]) / PIXEL_SIZE).round();
    Pixel {
        row: row.clamp(0.0, (OBS_H - 1) as f64) as usize,
        col: col.clamp(0.0, (OBS_W - 1) as f64) as usize,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn corner_cell_is_world_corner() {
        assert_eq!(pixel_to_world(Pixel::new(0, 0)), (0.25, -0.5));
        assert_eq!(world_to_pixel(0.25, -0.5), Pixel::new(0, 0));
    }

    #[test]
    fn row_follows_y_and_col_follows_x() {
        let (x, y) = pixel_to_world(Pixel::new(288, 68));
        assert!((x - (0.25 + 68.0 * 0.003125)).abs() < 1e-12);
        assert!((y - (-0.5 + 288.0 * 0.003125)).abs() < 1e-12);
        assert_eq!(world_to_pixel(x, y), Pixel::new(288, 68));
    }
}
