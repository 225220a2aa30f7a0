//! What an observation must be before a network may act on it: the right size, and heights
//! that are numbers. Colours are `u8`, so always inside 0..=255.

use super::AgentError;
use crate::vocab::{Observation, OBS_H, OBS_W};

/// Heights beyond this many metres above or below the table are no tabletop scene.
pub const MAX_ABS_HEIGHT: f32 = 10.0;

/// Refuses an observation of the wrong size (naming the expected one) or with a NaN, infinite
/// or absurd height (naming the first such cell).
pub fn check_observation(obs: &Observation) -> Result<(), AgentError> {
    let cells = OBS_H * OBS_W;
    if obs.color.len() != cells * 3 || obs.height.len() != cells {
        return Err(AgentError::Observation(format!(
            "expected a {OBS_H}×{OBS_W} observation ({} colour values, {cells} heights), found {} colour values and {} heights",
            cells * 3,
            obs.color.len(),
            obs.height.len()
        )));
    }
    if let Some((i, h)) = obs
        .height
        .iter()
        .enumerate()
        .find(|(_, h)| !(h.is_finite() && h.abs() <= MAX_ABS_HEIGHT))
    {
        return Err(AgentError::Observation(format!(
            "height {h} at row {}, column {}: heights must be finite metres within ±{MAX_ABS_HEIGHT}",
            i / OBS_W,
            i % OBS_W
        )));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sizes_and_heights_are_checked() {
        assert!(check_observation(&Observation::empty()).is_ok());
        let mut short = Observation::empty();
        short.height.pop();
        let e = check_observation(&short).unwrap_err().to_string();
        assert!(e.contains("320×160") && e.contains("51200 heights"), "{e}");
        for bad in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, 1e6] {
            let mut o = Observation::empty();
            o.height[OBS_W + 2] = bad;
            let e = check_observation(&o).unwrap_err().to_string();
            assert!(e.contains("row 1, column 2"), "{e}");
        }
    }
}
