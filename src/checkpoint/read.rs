//! One entry point for weight files: the format is told by the file's first bytes.

use super::error::CheckpointError;
use super::safetensors_file::read_safetensors;
use super::state_dict::StateDict;
use super::torch_zip::read_torch_zip;
use std::io::Read;
use std::path::Path;

/// Read a torch zip checkpoint (`.ckpt`, `.pth`; starts with `PK`) or a safetensors file, and
/// upcast floating-point tensors to f32.
pub fn read_weights(path: &Path) -> Result<StateDict, CheckpointError> {
    read_raw(path)?.upcast_f32()
}

/// Read a torch zip checkpoint or a safetensors file with its stored dtypes.
pub fn read_raw(path: &Path) -> Result<StateDict, CheckpointError> {
    let mut head = [0u8; 4];
    let n = std::fs::File::open(path)
        .and_then(|mut f| f.read(&mut head))
        .map_err(|e| CheckpointError::Io {
            path: path.to_path_buf(),
            source: e,
        })?;
    if n == 4 && &head == b"PK\x03\x04" {
        read_torch_zip(path)
    } else {
        read_safetensors(path)
    }
}
