//! safetensors files (a CLIP directory's `model.safetensors`, converted checkpoints, bundles).

use super::error::CheckpointError;
use super::state_dict::StateDict;
use candle_core::{DType, Device, Tensor};
use std::io::{Read, Seek, SeekFrom};
use std::path::Path;

const EXPECTED: &str = "safetensors file";

/// Read every tensor of a safetensors file, one tensor at a time (the whole file is never in
/// memory twice), checking the header and every tensor's extent first so that a truncated or
/// corrupt file gets a clear message; keys in name order, stored dtypes kept.
pub fn read_safetensors(path: &Path) -> Result<StateDict, CheckpointError> {
    let io = |e: std::io::Error| CheckpointError::Io {
        path: path.to_path_buf(),
        source: e,
    };
    let bad = |what: String| CheckpointError::Format {
        path: path.to_path_buf(),
        expected: EXPECTED,
        what,
    };
    let mut f = std::fs::File::open(path).map_err(io)?;
    let len = f.metadata().map_err(io)?.len();
    let mut n8 = [0u8; 8];
    f.read_exact(&mut n8).map_err(|_| {
        bad(format!(
            "only {len} bytes, no header (is the file complete?)"
        ))
    })?;
    let n = u64::from_le_bytes(n8);
    if n > len.saturating_sub(8) || n > 100 << 20 {
        return Err(bad(format!(
            "header length {n} does not fit the {len}-byte file (truncated or not safetensors)"
        )));
    }
    let mut header = vec![0u8; n as usize];
    f.read_exact(&mut header).map_err(io)?;
    let header: serde_json::Value =
        serde_json::from_slice(&header).map_err(|e| bad(format!("header is not JSON ({e})")))?;
    let obj = header
        .as_object()
        .ok_or_else(|| bad("header is not a JSON object".into()))?;
    let data_len = len - 8 - n;
    let mut items = Vec::new();
    for (name, info) in obj {
        if name == "__metadata__" {
            continue;
        }
        let dtype = match info["dtype"].as_str() {
            Some("F32") => DType::F32,
            Some("F16") => DType::F16,
            Some("BF16") => DType::BF16,
            Some("F64") => DType::F64,
            Some("I64") => DType::I64,
            Some("I32") => DType::I32,
            Some("U32") => DType::U32,
            Some("U8") => DType::U8,
            other => return Err(bad(format!("{name}: unsupported dtype {other:?}"))),
        };
        let shape: Vec<usize> = info["shape"]
            .as_array()
            .ok_or_else(|| bad(format!("{name}: no shape")))?
            .iter()
            .map(|v| {
                v.as_u64()
                    .map(|x| x as usize)
                    .ok_or_else(|| bad(format!("{name}: bad shape")))
            })
            .collect::<Result<_, _>>()?;
        let off = info["data_offsets"]
            .as_array()
            .ok_or_else(|| bad(format!("{name}: no data_offsets")))?;
        let (b, e) = match (
            off.first().and_then(|v| v.as_u64()),
            off.get(1).and_then(|v| v.as_u64()),
        ) {
            (Some(b), Some(e)) if b <= e => (b, e),
            _ => return Err(bad(format!("{name}: bad data_offsets"))),
        };
        let numel: usize = shape.iter().product();
        if (e - b) as usize != numel * dtype.size_in_bytes() {
            return Err(bad(format!(
                "{name}: {} data bytes for shape {shape:?} of {dtype:?}",
                e - b
            )));
        }
        if e > data_len {
            return Err(bad(format!(
                "{name}: data ends at byte {e} of a {data_len}-byte data section (the file is truncated)"
            )));
        }
        items.push((b, name.clone(), dtype, shape));
    }
    items.sort_by_key(|i| i.0);
    let mut entries = Vec::with_capacity(items.len());
    let mut buf = Vec::new();
    for (b, name, dtype, shape) in items {
        let numel: usize = shape.iter().product();
        buf.resize(numel * dtype.size_in_bytes(), 0);
        f.seek(SeekFrom::Start(8 + n + b)).map_err(io)?;
        f.read_exact(&mut buf).map_err(io)?;
        let t = Tensor::from_raw_buffer(&buf, dtype, &shape, &Device::Cpu)
            .map_err(CheckpointError::Candle)?;
        entries.push((name, t));
    }
    entries.sort_by(|a, b| a.0.cmp(&b.0));
    Ok(StateDict::new(entries, path.display().to_string()))
}
