//! One observation ↔ one safetensors file: `color` u8 `[320, 160, 3]` and `height` f32
//! `[320, 160]`, the frames of an episode file without their time axis.

use super::error::CameraError;
use crate::vocab::{Observation, OBS_H, OBS_W};
use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use std::collections::HashMap;
use std::path::Path;

/// The `format` metadata of an observation file.
pub const OBSERVATION_FORMAT: &str = "cliport-observation-v1";

/// The bytes of the safetensors file holding `obs`; `meta` adds metadata entries.
pub fn observation_bytes(
    obs: &Observation,
    meta: &[(&str, String)],
) -> Result<Vec<u8>, CameraError> {
    let bad = CameraError::Grid;
    let height: Vec<u8> = obs.height.iter().flat_map(|v| v.to_le_bytes()).collect();
    let tensors = vec![
        (
            "color",
            TensorView::new(Dtype::U8, vec![OBS_H, OBS_W, 3], &obs.color)
                .map_err(|e| bad(format!("colour map: {e}")))?,
        ),
        (
            "height",
            TensorView::new(Dtype::F32, vec![OBS_H, OBS_W], &height)
                .map_err(|e| bad(format!("height map: {e}")))?,
        ),
    ];
    let mut metadata: HashMap<String, String> = meta
        .iter()
        .map(|(k, v)| (k.to_string(), v.clone()))
        .collect();
    metadata.insert("format".into(), OBSERVATION_FORMAT.into());
    let bytes = safetensors::serialize(tensors, Some(metadata))
        .map_err(|e| bad(format!("serializing the observation: {e}")))?;
    Ok(crate::checkpoint::canonical_safetensors(bytes))
}

/// Writes `obs` to `path` atomically (a reader never sees half a file).
pub fn write_observation(
    path: &Path,
    obs: &Observation,
    meta: &[(&str, String)],
) -> Result<(), CameraError> {
    let bytes = observation_bytes(obs, meta)?;
    crate::atomic_file::atomic_write(path, &bytes).map_err(|e| CameraError::Write {
        path: path.to_path_buf(),
        detail: e.to_string(),
    })
}

/// Reads an observation file written by [`write_observation`].
pub fn read_observation(path: &Path) -> Result<Observation, CameraError> {
    let bytes = std::fs::read(path).map_err(|source| CameraError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let bad = |detail: String| CameraError::Image {
        path: path.to_path_buf(),
        detail,
    };
    let st = SafeTensors::deserialize(&bytes).map_err(|e| bad(e.to_string()))?;
    let tensor = |name: &str, dtype: Dtype, shape: &[usize]| -> Result<Vec<u8>, CameraError> {
        let t = st
            .tensor(name)
            .map_err(|_| bad(format!("no `{name}` tensor")))?;
        if t.dtype() != dtype || t.shape() != shape {
            return Err(bad(format!(
                "`{name}` is {:?} {:?}, expected {dtype:?} {shape:?}",
                t.dtype(),
                t.shape()
            )));
        }
        Ok(t.data().to_vec())
    };
    let color = tensor("color", Dtype::U8, &[OBS_H, OBS_W, 3])?;
    let height = tensor("height", Dtype::F32, &[OBS_H, OBS_W])?
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    Ok(Observation { color, height })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips() {
        let mut obs = Observation::empty();
        obs.color[5] = 200;
        obs.height[7] = 0.125;
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("obs.safetensors");
        write_observation(&path, &obs, &[("source", "test".into())]).unwrap();
        assert_eq!(read_observation(&path).unwrap(), obs);
    }
}
