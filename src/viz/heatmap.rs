//! Heatmaps laid over the colour map.

/// Colour of a normalised value `v` ∈ [0, 1] on an inferno-like ramp (dark purple → yellow).
pub fn heat_color(v: f32) -> [u8; 3] {
    const STOPS: [[f32; 3]; 5] = [
        [0.0, 0.0, 4.0],
        [87.0, 16.0, 110.0],
        [188.0, 55.0, 84.0],
        [249.0, 142.0, 9.0],
        [252.0, 255.0, 164.0],
    ];
    let v = if v.is_finite() {
        v.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let x = v * (STOPS.len() - 1) as f32;
    let i = (x.floor() as usize).min(STOPS.len() - 2);
    let t = x - i as f32;
    let mut out = [0u8; 3];
    for c in 0..3 {
        out[c] = (STOPS[i][c] + t * (STOPS[i + 1][c] - STOPS[i][c])).round() as u8;
    }
    out
}

/// Blends `map` (row-major, same cells as `rgb`, any non-negative scale) over the RGB buffer
/// `rgb`: each cell normalised by the map's maximum, opacity growing with the value, so cells
/// the policy ignores keep the scene visible. A map that is all zero leaves `rgb` unchanged.
pub fn overlay_heatmap(rgb: &mut [u8], map: &[f32]) {
    let max = map
        .iter()
        .copied()
        .filter(|v| v.is_finite())
        .fold(0.0f32, f32::max);
    if max <= 0.0 {
        return;
    }
    for (px, &m) in rgb.chunks_exact_mut(3).zip(map) {
        let v = if m.is_finite() {
            (m / max).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let alpha = 0.15 + 0.8 * v.sqrt();
        let heat = heat_color(v);
        for c in 0..3 {
            px[c] = (f32::from(px[c]) * 0.45 * (1.0 - alpha) + f32::from(heat[c]) * alpha).round()
                as u8;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ramp_ends_and_is_monotone_in_brightness() {
        assert_eq!(heat_color(0.0), [0, 0, 4]);
        assert_eq!(heat_color(1.0), [252, 255, 164]);
        assert_eq!(heat_color(f32::NAN), heat_color(0.0));
        let lum = |c: [u8; 3]| c.iter().map(|&x| x as u32).sum::<u32>();
        let mut last = 0;
        for i in 0..=20 {
            let l = lum(heat_color(i as f32 / 20.0));
            assert!(l >= last, "brightness drops at {i}");
            last = l;
        }
    }

    #[test]
    fn peak_cell_is_brightest_and_zero_map_is_a_no_op() {
        let mut rgb = vec![100u8; 3 * 4];
        overlay_heatmap(&mut rgb, &[0.0, 0.0, 0.0, 0.0]);
        assert_eq!(rgb, vec![100u8; 12]);
        overlay_heatmap(&mut rgb, &[0.0, 0.1, 2.0, 0.5]);
        let sum = |i: usize| rgb[3 * i..3 * i + 3].iter().map(|&x| x as u32).sum::<u32>();
        assert!(sum(2) > sum(3) && sum(2) > sum(1) && sum(2) > sum(0));
        let peak = heat_color(1.0);
        assert!(
            (0..3).all(|c| (rgb[6 + c] as i32 - peak[c] as i32).abs() <= 15),
            "{:?}",
            &rgb[6..9]
        );
    }
}
