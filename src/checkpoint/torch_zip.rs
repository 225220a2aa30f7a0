//! PyTorch zip checkpoints (`torch.save`, Lightning `.ckpt`, `.pth`): both the torch 1.x layout
//! (`archive/data.pkl`, `archive/data/N`) and the current one (entries under the file's stem,
//! `.format_version`, `byteorder`).
//!
//! The pickle is parsed by [`super::pickle`], a bounded reader of the subset `torch.save`
//! writes (it finds `state_dict` inside a Lightning checkpoint and skips the non-tensor entries
//! beside it). Sizes are checked before anything is allocated: a pickle of at most
//! [`MAX_PICKLE_BYTES`], storages whose declared size is their zip entry's size, views inside
//! their storage and of at most [`MAX_VIEW_RATIO`] × its elements. The tensor data is read here rather
//! than by candle's `PthTensors`, which refuses views that are neither C- nor Fortran-contiguous:
//! each storage is read once from the zip, and every tensor is cut out of it by its offset and
//! strides (views into a larger storage, reshaped views, shared storages).

use super::error::CheckpointError;
use super::pickle::{pickled_tensors, PickleError, PickledTensor as TensorInfo};
use super::state_dict::StateDict;
use candle_core::{Device, Tensor};
use std::collections::HashMap;
use std::io::{Read, Seek};
use std::path::Path;

const EXPECTED: &str = "PyTorch zip checkpoint (.ckpt / .pth)";

/// The largest `data.pkl` read (a CLIPort Lightning checkpoint's is well under 1 MB).
pub const MAX_PICKLE_BYTES: u64 = 256 << 20;
/// A view may hold at most this many times its storage's elements (stride-0 broadcasts).
pub const MAX_VIEW_RATIO: usize = 64;

pub const RULE_PICKLE_SIZE: &str = "data.pkl is at most 256 MiB";
pub const RULE_STORAGE_SIZE: &str = "a storage's declared size is its data entry's size";
pub const RULE_VIEW: &str =
    "a tensor view lies inside its storage and holds at most 64× its elements";

/// Read every tensor of a torch zip file: the `state_dict` entry of a Lightning checkpoint, or
/// (when there is none) the top-level dict of a plain `torch.save(state_dict)`. Tensors keep their stored dtype
/// (use [`StateDict::upcast_f32`] for float16 weights).
pub fn read_torch_zip(path: &Path) -> Result<StateDict, CheckpointError> {
    let file = std::fs::File::open(path).map_err(|e| CheckpointError::Io {
        path: path.to_path_buf(),
        source: e,
    })?;
    read_torch_zip_from(std::io::BufReader::new(file), path)
}

/// [`read_torch_zip`] on any seekable source; `path` names it in errors.
pub fn read_torch_zip_from<R: Read + Seek>(
    reader: R,
    path: &Path,
) -> Result<StateDict, CheckpointError> {
    let format = |what: String| CheckpointError::Format {
        path: path.to_path_buf(),
        expected: EXPECTED,
        what,
    };
    let rule = |(rule, detail): (&'static str, String)| CheckpointError::Rule {
        path: path.to_path_buf(),
        format: EXPECTED,
        rule,
        detail,
    };
    let mut zip = zip::ZipArchive::new(reader)
        .map_err(|e| format(format!("not a zip archive ({e}); is the file complete?")))?;
    check_byte_order(&mut zip).map_err(format)?;

    // A Lightning checkpoint keeps the weights in `state_dict` (other top-level entries may be
    // tensors too, e.g. the best score); a plain `torch.save(model.state_dict())` has them at the top.
    let pickles = read_pickles(&mut zip).map_err(|e| match e {
        StorageError::Rule(r) => rule(r),
        StorageError::Format(f) => format(f),
    })?;
    let infos = match tensor_infos(&pickles, Some("state_dict")) {
        Ok(infos) => infos,
        Err(_) => tensor_infos(&pickles, None)
            .map_err(|e| rule((e.rule, format!("data.pkl: {}", e.detail))))?,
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
            let storage = read_storage(&mut zip, &info).map_err(|e| match e {
                StorageError::Rule(r) => rule(r),
                StorageError::Format(f) => format(f),
            })?;
            storages.insert(info.path.clone(), storage);
        }
        let storage = &storages[&info.path];
        let tensor = cut_view(storage, &info).map_err(rule)?;
        entries.push((info.name, tensor));
    }
    Ok(StateDict::new(entries, path.display().to_string()))
}

/// Every `…data.pkl` entry: (the folder its storages are in, its bytes).
fn read_pickles<R: Read + Seek>(
    zip: &mut zip::ZipArchive<R>,
) -> Result<Vec<(String, Vec<u8>)>, StorageError> {
    let names: Vec<String> = zip
        .file_names()
        .filter_map(|n| n.ok().map(|n| n.into_owned()))
        .filter(|n| n.ends_with("data.pkl"))
        .collect();
    let mut out = Vec::with_capacity(names.len());
    for name in names {
        let corrupt = |e: String| StorageError::Format(format!("reading {name}: {e}"));
        let entry = zip.by_name(&name).map_err(|e| corrupt(e.to_string()))?;
        let mut bytes = Vec::new();
        entry
            .take(MAX_PICKLE_BYTES + 1)
            .read_to_end(&mut bytes)
            .map_err(|e| corrupt(e.to_string()))?;
        if bytes.len() as u64 > MAX_PICKLE_BYTES {
            return Err(StorageError::Rule((
                RULE_PICKLE_SIZE,
                format!("{name} is larger"),
            )));
        }
        let dir = name.strip_suffix(".pkl").unwrap_or(&name).to_string();
        out.push((dir, bytes));
    }
    Ok(out)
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

/// The tensors of every pickle (the dict under `key` when given).
fn tensor_infos(
    pickles: &[(String, Vec<u8>)],
    key: Option<&str>,
) -> Result<Vec<TensorInfo>, PickleError> {
    let mut out = Vec::new();
    for (dir, data) in pickles {
        out.extend(pickled_tensors(data, dir, key)?);
    }
    Ok(out)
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

enum StorageError {
    Rule((&'static str, String)),
    Format(String),
}

/// The whole storage `info.path` as a flat tensor of `info.dtype`.
fn read_storage<R: Read + Seek>(
    zip: &mut zip::ZipArchive<R>,
    info: &TensorInfo,
) -> Result<Tensor, StorageError> {
    let entry = zip.by_name(&info.path).map_err(|e| {
        StorageError::Format(format!(
            "tensor {} has no data entry {} ({e})",
            info.name, info.path
        ))
    })?;
    let declared = entry.size();
    let want = info
        .storage_size
        .checked_mul(info.dtype.size_in_bytes())
        .filter(|&w| w as u64 == declared);
    let Some(want) = want else {
        return Err(StorageError::Rule((
            RULE_STORAGE_SIZE,
            format!(
                "storage {} of {} declares {} × {:?}, its entry holds {declared} bytes",
                info.path, info.name, info.storage_size, info.dtype
            ),
        )));
    };
    let mut bytes = Vec::new();
    entry
        .take(want as u64 + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| {
            StorageError::Format(format!("reading {} for {}: {e}", info.path, info.name))
        })?;
    if bytes.len() != want {
        return Err(StorageError::Format(format!(
            "storage {} of {} holds {} bytes, expected {want} ({} × {:?}); the file is truncated or corrupt",
            info.path,
            info.name,
            bytes.len(),
            info.storage_size,
            info.dtype
        )));
    }
    Tensor::from_raw_buffer(&bytes, info.dtype, &[info.storage_size], &Device::Cpu)
        .map_err(|e| StorageError::Format(format!("storage {}: {e}", info.path)))
}

/// The tensor `info` describes: `storage[offset + Σ i_d·stride_d]` over its shape.
fn cut_view(storage: &Tensor, info: &TensorInfo) -> Result<Tensor, (&'static str, String)> {
    let (dims, strides, offset) = (&info.dims, &info.strides, info.offset);
    let bad = |why: String| {
        (
            RULE_VIEW,
            format!(
                "tensor {} ({dims:?}, strides {strides:?}, offset {offset}): {why}",
                info.name
            ),
        )
    };
    let numel = dims
        .iter()
        .try_fold(1usize, |n, &d| n.checked_mul(d))
        .filter(|&n| n <= info.storage_size.saturating_mul(MAX_VIEW_RATIO).max(1))
        .ok_or_else(|| {
            bad(format!(
                "more elements than {MAX_VIEW_RATIO}× the storage's"
            ))
        })?;
    if numel == 0 {
        return Tensor::zeros(dims.as_slice(), info.dtype, &Device::Cpu)
            .map_err(|e| bad(e.to_string()));
    }
    let last = dims.iter().zip(strides).try_fold(offset, |acc, (d, s)| {
        (d - 1).checked_mul(*s).and_then(|x| acc.checked_add(x))
    });
    match last {
        Some(last) if last < info.storage_size && info.storage_size <= u32::MAX as usize => {}
        _ => {
            return Err(bad(format!(
                "reaches beyond a storage of {} elements",
                info.storage_size
            )))
        }
    }
    let contiguous = {
        let mut want = 1usize;
        let mut ok = true;
        for (d, s) in dims.iter().zip(strides).rev() {
            if *d > 1 && *s != want {
                ok = false;
            }
            want *= d;
        }
        ok
    };
    let r = if contiguous {
        storage
            .narrow(0, offset, numel)
            .and_then(|t| t.reshape(dims.as_slice()))
    } else {
        let mut idx = Vec::with_capacity(numel);
        let mut pos = vec![0usize; dims.len()];
        for _ in 0..numel {
            idx.push((offset + pos.iter().zip(strides).map(|(p, s)| p * s).sum::<usize>()) as u32);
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
    r.map_err(|e| bad(e.to_string()))
}
