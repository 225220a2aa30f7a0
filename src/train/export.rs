//! A training checkpoint as a self-contained weights folder: `model.safetensors` with every
//! tensor of the network under the original key names (the frozen CLIP copied into each
//! semantic stream, so `model::load_cliport` reads it like any converted checkpoint) and
//! `config.json` (the exact `ModelConfig`, including the rotation count a key list cannot show).

use super::trainer::load_checkpoint_state;
use super::TrainError;
use candle_core::{DType, Tensor};
use std::collections::HashMap;
use std::path::Path;

/// What [`export`] wrote.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ExportReport {
    pub tensors: usize,
    pub bytes: u64,
    pub step: u64,
}

/// Writes `out/model.safetensors` (f16 floats when `f16`) and `out/config.json` from the
/// checkpoint folder `ckpt`; both through temp files and renames.
pub fn export(ckpt: &Path, out: &Path, f16: bool) -> Result<ExportReport, TrainError> {
    let (settings, step, state) = load_checkpoint_state(ckpt)?;
    std::fs::create_dir_all(out).map_err(|e| TrainError::io(out, e))?;
    let mut map: HashMap<String, Tensor> = HashMap::new();
    for (k, t) in state {
        let t = if f16 && t.dtype() == DType::F32 {
            t.to_dtype(DType::F16)?
        } else {
            t
        };
        map.insert(k, t);
    }
    let tmp = out.join("model.safetensors.tmp");
    candle_core::safetensors::save(&map, &tmp)?;
    let dst = out.join("model.safetensors");
    std::fs::rename(&tmp, &dst).map_err(|e| TrainError::io(&dst, e))?;
    let json = serde_json::to_string_pretty(&settings.model)
        .map_err(|e| TrainError::Data(e.to_string()))?;
    let tmp = out.join("config.json.tmp");
    std::fs::write(&tmp, json).map_err(|e| TrainError::io(&tmp, e))?;
    std::fs::rename(&tmp, out.join("config.json")).map_err(|e| TrainError::io(out, e))?;
    let bytes = std::fs::metadata(&dst).map(|m| m.len()).unwrap_or(0);
    Ok(ExportReport {
        tensors: map.len(),
        bytes,
        step,
    })
}
