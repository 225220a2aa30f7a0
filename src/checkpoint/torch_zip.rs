//! PyTorch zip checkpoints (`torch.save`, Lightning `.ckpt`, `.pth`): both the torch 1.x layout
//! (`archive/data.pkl`, `archive/data/N`) and the current one (entries under the file's stem,
//! `.format_version`, `byteorder`).
//!
//! The pickle is parsed by `candle_core::pickle` (it finds `state_dict` inside a Lightning
//! checkpoint and skips the non-tensor entries beside it). The tensor data is read here rather
//! than by candle's `PthTensors`, which refuses views that are neither C- nor Fortran-contiguous:
//! each storage is read once from the zip, and every tensor is cut out of it by its offset and
//! strides (views into a larger storage, reshaped views, shared storages).

use super::error::CheckpointError;
use super::state_dict::StateDict;
use candle_core::pickle::TensorInfo;
use candle_core::{Device, Tensor};
use std::collections::HashMap;
use std::io::Read;
use std::path::Path;

const EXPECTED: &str = "PyTorch zip checkpoint (.ckpt / .pth)";

/// Read every tensor of a torch zip file: the `state_dict` entry of a Lightning checkpoint, or
/// (when there is none) the top-level dict of a plain `torch.save(state_dict)`. Tensors keep their stored dtype
/// (use [`StateDict::upcast_f32`] for float16 weights).
pub fn read_torch_zip(path: &Path) -> Result<StateDict, CheckpointError> {
    let format = |what: String| CheckpointError::Format {
        path: path.to_path_buf(),
        expected: EXPECTED,
        what,
    };
    let io = |e: std::io::Error| CheckpointError::Io {
        path: path.to_path_buf(),
        source: e,
    };
    let file = std::fs::File::open(path).map_err(io)?;
    let mut zip = zip::ZipArchive::new(std::io::BufReader::new(file))
        .map_err(|e| format(format!("not a zip archive ({e}); is the file complete?")))?;
    check_byte_order(&mut zip).map_err(format)?;

    // A Lightning checkpoint keeps the weights in `state_dict` (other top-level entries may be
    // tensors too, e.g. the best score); a plain `torch.save(model.state_dict())` has them at the top.
    let infos = match tensor_infos(path, Some("state_dict")) {
        Ok(infos) => infos,
        Err(_) => tensor_infos(path, None).map_err(format)?,
    };
    let infos = file_order(infos);
    if infos.is_empty() {
        return Err(CheckpointError::NotFound {
            path: path.to_path_buf(),
            what: "the checkpoint holds no tensors".into(),
        });
    }

    let mut storages: HashMap<String, Tensor> = HashMap::new();
    let mut entries = Vec::with_capacity(infos.len());
    for info in infos {
        if !storages.contains_key(&info.path) {
            let storage = read_storage(&mut zip, &info).map_err(format)?;
            storages.insert(info.path.clone(), storage);
        }
        let storage = &storages[&info.path];
        let tensor = cut_view(storage, &info).map_err(format)?;
        entries.push((info.name, tensor));
    }
    Ok(StateDict::new(entries, path.display().to_string()))
}

/// candle's pickle reader returns each `SETITEMS` batch reversed; torch numbers storages in the
/// order it pickles them, so (storage number, reversed position) restores the state-dict order
/// (exactly, for tensors that do not share storages across batches of 1000).
fn file_order(infos: Vec<TensorInfo>) -> Vec<TensorInfo> {
    let mut keyed: Vec<(u64, std::cmp::Reverse<usize>, TensorInfo)> = infos
        .into_iter()
        .enumerate()
        .map(|(i, info)| {
            let n = info
                .path
                .rsplit('/')
                .next()
                .and_then(|s| s.parse::<u64>().ok())
                .unwrap_or(u64::MAX);
            (n, std::cmp::Reverse(i), info)
        })
        .collect();
    keyed.sort_by_key(|k| (k.0, k.1));
    keyed.into_iter().map(|(_, _, info)| info).collect()
}

/// candle's pickle reader, with a panic in it turned into an error.
fn tensor_infos(path: &Path, key: Option<&str>) -> Result<Vec<TensorInfo>, String> {
    let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        candle_core::pickle::read_pth_tensor_info(path, false, key)
    }));
    match r {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(e)) => Err(format!("cannot parse the pickle: {e}")),
        Err(_) => Err("the pickle reader failed on malformed data".into()),
    }
}

fn check_byte_order<R: Read + std::io::Seek>(zip: &mut zip::ZipArchive<R>) -> Result<(), String> {
    let name = zip
        .file_names()
        .filter_map(|n| n.ok().map(|n| n.into_owned()))
        .find(|n| n.ends_with("/byteorder") || n == "byteorder");
    if let Some(name) = name {
        let mut s = String::new();
        zip.by_name(&name)
            .map_err(|e| e.to_string())?
            .read_to_string(&mut s)
            .map_err(|e| format!("reading {name}: {e}"))?;
        if s.trim() != "little" {
            return Err(format!(
                "tensors are stored {:?}-endian; only little-endian checkpoints are supported",
                s.trim()
            ));
        }
    }
    Ok(())
}

/// The whole storage `info.path` as a flat tensor of `info.dtype`.
fn read_storage<R: Read + std::io::Seek>(
    zip: &mut zip::ZipArchive<R>,
    info: &TensorInfo,
) -> Result<Tensor, String> {
    let mut entry = zip
        .by_name(&info.path)
        .map_err(|e| format!("tensor {} has no data entry {} ({e})", info.name, info.path))?;
    let want = info.storage_size * info.dtype.size_in_bytes();
    let mut bytes = Vec::with_capacity(want);
    entry
        .read_to_end(&mut bytes)
        .map_err(|e| format!("reading {} for {}: {e}", info.path, info.name))?;
    if bytes.len() != want {
        return Err(format!(
            "storage {} of {} holds {} bytes, expected {want} ({} × {:?}); the file is truncated or corrupt",
            info.path,
            info.name,
            bytes.len(),
            info.storage_size,
            info.dtype
        ));
    }
    Tensor::from_raw_buffer(&bytes, info.dtype, &[info.storage_size], &Device::Cpu)
        .map_err(|e| format!("storage {}: {e}", info.path))
}

/// The tensor `info` describes: `storage[offset + Σ i_d·stride_d]` over its shape.
fn cut_view(storage: &Tensor, info: &TensorInfo) -> Result<Tensor, String> {
    let layout = &info.layout;
    let dims = layout.dims().to_vec();
    let strides = layout.stride().to_vec();
    let offset = layout.start_offset() / info.dtype.size_in_bytes();
    let numel: usize = dims.iter().product();
    let bad = |why: &str| {
        format!(
            "tensor {} ({dims:?}, strides {strides:?}, offset {offset}): {why}",
            info.name
        )
    };
    if numel == 0 {
        return Tensor::zeros(dims.as_slice(), info.dtype, &Device::Cpu)
            .map_err(|e| bad(&e.to_string()));
    }
    let last = offset
        + dims
            .iter()
            .zip(&strides)
            .map(|(d, s)| (d - 1) * s)
            .sum::<usize>();
    if last >= info.storage_size {
        return Err(bad(&format!(
            "reaches element {last} of a storage of {}",
            info.storage_size
        )));
    }
    let r = if layout.is_contiguous() {
        storage
            .narrow(0, offset, numel)
            .and_then(|t| t.reshape(dims.as_slice()))
    } else {
        let mut idx = Vec::with_capacity(numel);
        let mut pos = vec![0usize; dims.len()];
        for _ in 0..numel {
            idx.push((offset + pos.iter().zip(&strides).map(|(p, s)| p * s).sum::<usize>()) as u32);
            for d in (0..dims.len()).rev() {
                pos[d] += 1;
                if pos[d] < dims[d] {
                    break;
                }
                pos[d] = 0;
            }
        }
        Tensor::from_vec(idx, numel, &Device::Cpu)
            .and_then(|i| storage.index_select(&i, 0))
            .and_then(|t| t.reshape(dims.as_slice()))
    };
    r.map_err(|e| bad(&e.to_string()))
}
