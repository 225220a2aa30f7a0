//! The model's input grid against the observation's. The original sees the 320×160
//! observation as it is; a faster preset may see it subsampled by an integer stride
//! (`ModelConfig::obs_stride`): colour averaged over each `s × s` block, heights maxed (an
//! object's top survives). Its pick and place pixels are then cells of the coarse grid, which
//! map back to the centre of their block in the observation; labels map the other way.

use crate::vocab::{Pixel, OBS_CHANNELS, OBS_H, OBS_W};
use candle_core::Result;
use std::borrow::Cow;

/// The model input for a full observation `hwc` (`OBS_H × OBS_W × 6`, RGB + heights ×3): the
/// observation itself (borrowed) at stride 1.
pub fn model_input(hwc: &[f32], stride: usize) -> Result<Cow<'_, [f32]>> {
    if hwc.len() != OBS_H * OBS_W * OBS_CHANNELS {
        candle_core::bail!(
            "observation has {} values, expected {OBS_H}×{OBS_W}×{OBS_CHANNELS}",
            hwc.len()
        );
    }
    if stride <= 1 {
        return Ok(Cow::Borrowed(hwc));
    }
    if !OBS_H.is_multiple_of(stride) || !OBS_W.is_multiple_of(stride) {
        candle_core::bail!("stride {stride} does not divide the {OBS_H}×{OBS_W} observation");
    }
    let (h, w) = (OBS_H / stride, OBS_W / stride);
    const C: usize = OBS_CHANNELS;
    let n = (stride * stride) as f32;
    let mut out = vec![0f32; h * w * C];
    for r in 0..h {
        for c in 0..w {
            let cell = &mut out[(r * w + c) * C..(r * w + c + 1) * C];
            cell[3..].fill(f32::NEG_INFINITY);
            for dr in 0..stride {
                for dc in 0..stride {
                    let i = ((r * stride + dr) * OBS_W + c * stride + dc) * C;
                    for ch in 0..3 {
                        cell[ch] += hwc[i + ch] / n;
                    }
                    for ch in 3..C {
                        cell[ch] = cell[ch].max(hwc[i + ch]);
                    }
                }
            }
        }
    }
    Ok(Cow::Owned(out))
}

/// The coarse cell holding observation pixel `p`.
pub fn to_model(p: Pixel, stride: usize) -> Pixel {
    let s = stride.max(1);
    Pixel::new(p.row / s, p.col / s)
}

/// Observation cells (`row · OBS_W + col`) as a distribution over the model's grid (`w`
/// columns, stride `s`): each coarse cell weighted by how many of the cells fall in it, as flat
/// indices `row · w + col` in increasing order.
pub fn cells_to_model(cells: &[u32], stride: usize, w: usize) -> Vec<(usize, f32)> {
    let s = stride.max(1);
    let mut idx: Vec<usize> = cells
        .iter()
        .map(|&k| {
            let (r, c) = (k as usize / OBS_W, k as usize % OBS_W);
            (r / s) * w + c / s
        })
        .collect();
    idx.sort_unstable();
    let mut out: Vec<(usize, f32)> = Vec::new();
    for i in idx {
        match out.last_mut() {
            Some((j, n)) if *j == i => *n += 1.0,
            _ => out.push((i, 1.0)),
        }
    }
    out
}

/// The observation pixel at the centre of coarse cell `p`.
pub fn to_observation(p: Pixel, stride: usize) -> Pixel {
    let s = stride.max(1);
    Pixel::new(p.row * s + s / 2, p.col * s + s / 2)
}

/// A coarse `h × w` map spread over the observation grid (each value on its `s × s` block),
/// for pictures; the identity for stride 1.
pub fn to_observation_map(map: Vec<f32>, stride: usize) -> Vec<f32> {
    let s = stride.max(1);
    if s == 1 {
        return map;
    }
    let w = OBS_W / s;
    (0..OBS_H * OBS_W)
        .map(|i| {
            let (r, c) = (i / OBS_W / s, i % OBS_W / s);
            map.get(r * w + c).copied().unwrap_or(0.0)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colour_is_averaged_heights_maxed() {
        let mut hwc = vec![0f32; OBS_H * OBS_W * 6];
        // One 2×2 block: colours 0, 10, 20, 30 in red; a 4 cm top in one cell.
        for (k, (r, c)) in [(0, 0), (0, 1), (1, 0), (1, 1)].into_iter().enumerate() {
            hwc[(r * OBS_W + c) * 6] = 10.0 * k as f32;
        }
        for ch in 3..6 {
            hwc[(OBS_W + 1) * 6 + ch] = 0.04;
        }
        let x = model_input(&hwc, 2).unwrap();
        assert_eq!(x.len(), (OBS_H / 2) * (OBS_W / 2) * 6);
        assert_eq!(x[0], 15.0);
        assert_eq!(&x[3..6], &[0.04; 3]);
        assert_eq!(x[6..12], [0.0; 6], "the next block is empty");
        assert_eq!(*model_input(&hwc, 1).unwrap(), *hwc);
        assert!(model_input(&hwc[1..], 2).is_err());
        assert!(model_input(&hwc, 3).is_err(), "3 does not divide 160");
    }

    #[test]
    fn pixels_map_both_ways() {
        let p = Pixel::new(101, 57);
        assert_eq!(to_model(p, 2), Pixel::new(50, 28));
        assert_eq!(to_observation(Pixel::new(50, 28), 2), Pixel::new(101, 57));
        assert_eq!(
            to_model(to_observation(Pixel::new(7, 3), 4), 4),
            Pixel::new(7, 3)
        );
        assert_eq!(to_observation(p, 1), p);
        let m: Vec<f32> = (0..(OBS_H / 2) * (OBS_W / 2)).map(|i| i as f32).collect();
        let full = to_observation_map(m.clone(), 2);
        assert_eq!(full.len(), OBS_H * OBS_W);
        assert_eq!(full[OBS_W + 1], 0.0);
        assert_eq!(full[2], 1.0);
        assert_eq!(full[2 * OBS_W], (OBS_W / 2) as f32);
    }
}
