//! The observation a policy receives (spec `tasks.md` §3.5).

use super::pixel::{OBS_H, OBS_W};

/// Channels of the network input: R, G, B (0..255 as float), H, H, H (metres).
pub const OBS_CHANNELS: usize = 6;

/// Top-down colour and height maps over the observation bounds.
///
/// `color` is row-major HWC `[OBS_H][OBS_W][3]` (RGB 0..255), `height` row-major `[OBS_H][OBS_W]`
/// in metres above the table. Row = world y, column = world x (see [`super::Pixel`]).
#[derive(Debug, Clone, PartialEq)]
pub struct Observation {
    pub color: Vec<u8>,
    pub height: Vec<f32>,
}

impl Observation {
    /// An empty observation: every cell unseen (black, height 0).
    pub fn empty() -> Self {
        Self {
            color: vec![0; OBS_H * OBS_W * 3],
            height: vec![0.0; OBS_H * OBS_W],
        }
    }

    pub fn rgb(&self, row: usize, col: usize) -> [u8; 3] {
        let i = (row * OBS_W + col) * 3;
        [self.color[i], self.color[i + 1], self.color[i + 2]]
    }

    pub fn height_at(&self, row: usize, col: usize) -> f32 {
        self.height[row * OBS_W + col]
    }

    /// The 6-channel network input `[OBS_H][OBS_W][6]` = R, G, B, H, H, H as f32, row-major HWC.
    pub fn to_input_hwc(&self) -> Vec<f32> {
        let mut out = Vec::with_capacity(OBS_H * OBS_W * OBS_CHANNELS);
        for i in 0..OBS_H * OBS_W {
            let h = self.height[i];
            out.extend_from_slice(&[
                self.color[3 * i] as f32,
                self.color[3 * i + 1] as f32,
                self.color[3 * i + 2] as f32,
                h,
                h,
                h,
            ]);
        }
        out
    }
}
