//! safetensors files (a CLIP directory's `model.safetensors`, converted checkpoints).

use super::error::CheckpointError;
use super::state_dict::StateDict;
use candle_core::Device;
use std::path::Path;

const EXPECTED: &str = "safetensors file";

/// Read every tensor of a safetensors file (keys in name order, stored dtypes kept).
pub fn read_safetensors(path: &Path) -> Result<StateDict, CheckpointError> {
    let bytes = std::fs::read(path).map_err(|e| CheckpointError::Io {
        path: path.to_path_buf(),
        source: e,
    })?;
    let format = |what: String| CheckpointError::Format {
        path: path.to_path_buf(),
        expected: EXPECTED,
        what,
    };
    // Validate the header and sizes first: a clear message for truncated or corrupt files.
    safetensors::SafeTensors::deserialize(&bytes)
        .map_err(|e| format(format!("{e} (is the file complete?)")))?;
    let r =
        std::panic::catch_unwind(|| candle_core::safetensors::load_buffer(&bytes, &Device::Cpu));
    let map = match r {
        Ok(Ok(m)) => m,
        Ok(Err(e)) => return Err(format(e.to_string())),
        Err(_) => return Err(format("malformed tensor data".into())),
    };
    let mut entries: Vec<_> = map.into_iter().collect();
    entries.sort_by(|a, b| a.0.cmp(&b.0));
    Ok(StateDict::new(entries, path.display().to_string()))
}
