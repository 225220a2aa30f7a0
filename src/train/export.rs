//! A training checkpoint as a self-contained weights folder: `model.safetensors` with every
//! tensor of the network under the original key names (the frozen CLIP copied into each
//! semantic stream, so `model::load_cliport` reads it like any converted checkpoint) and
//! `config.json` (the exact `ModelConfig`, including the rotation count a key list cannot show).

use super::trainer::load_checkpoint_state;
use super::TrainError;
use candle_core::{DType, Tensor};
use std::collections::{BTreeMap, HashMap};
use std::path::Path;

pub use crate::model::load::CONFIG_METADATA;
use crate::model::load::{BUNDLE_CONFIG, BUNDLE_WEIGHTS};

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
    export_average(&[ckpt], out, f16)
}

/// As [`export`], with the element-wise mean of the weights of several checkpoints of one
/// network (e.g. the last few of a run: averaging the iterates of batch-size-1 training
/// smooths its noise). The frozen CLIP is identical in all of them, so its mean is itself up
/// to float rounding. Every checkpoint must hold the same network (model config, keys,
/// shapes); the report's step is the latest of their steps.
pub fn export_average(ckpts: &[&Path], out: &Path, f16: bool) -> Result<ExportReport, TrainError> {
    let Some((first, rest)) = ckpts.split_first() else {
        return Err(TrainError::Data("no checkpoint to export".into()));
    };
    let (settings, mut step, mut state) = load_checkpoint_state(first)?;
    for ckpt in rest {
        let (other, s, other_state) = load_checkpoint_state(ckpt)?;
        if other.model != settings.model {
            return Err(TrainError::Data(format!(
                "`{}` holds another network than `{}` (model configs differ); only checkpoints \
                 of one network can be averaged",
                ckpt.display(),
                first.display()
            )));
        }
        for (k, acc) in state.iter_mut() {
            let t = other_state.get(k).ok_or_else(|| {
                TrainError::Data(format!("`{}` lacks the tensor `{k}`", ckpt.display()))
            })?;
            if t.dims() != acc.dims() {
                return Err(TrainError::Data(format!(
                    "`{k}` is {:?} in `{}` but {:?} in `{}`",
                    t.dims(),
                    ckpt.display(),
                    acc.dims(),
                    first.display()
                )));
            }
            *acc = (&*acc + t)?;
        }
        step = step.max(s);
    }
    if !rest.is_empty() {
        let n = ckpts.len() as f64;
        for t in state.values_mut() {
            *t = (&*t / n)?;
        }
    }
    std::fs::create_dir_all(out).map_err(|e| TrainError::io(out, e))?;
    let mut map: BTreeMap<String, Tensor> = BTreeMap::new();
    for (k, t) in state {
        let t = if f16 && t.dtype() == DType::F32 {
            t.to_dtype(DType::F16)?
        } else {
            t
        };
        map.insert(k, t);
    }
    let json = serde_json::to_string_pretty(&settings.model)
        .map_err(|e| TrainError::Data(e.to_string()))?;
    let dst = out.join(BUNDLE_WEIGHTS);
    let meta = HashMap::from([(CONFIG_METADATA.to_string(), json.clone())]);
    crate::checkpoint::write_safetensors(&dst, &map, meta)?;
    let cfg_path = out.join(BUNDLE_CONFIG);
    crate::atomic_file::atomic_write(&cfg_path, json.as_bytes())
        .map_err(|e| TrainError::io(&cfg_path, e))?;
    let bytes = std::fs::metadata(&dst).map(|m| m.len()).unwrap_or(0);
    Ok(ExportReport {
        tensors: map.len(),
        bytes,
        step,
    })
}
