//! safetensors files (a CLIP directory's `model.safetensors`, converted checkpoints, bundles).

use super::error::CheckpointError;
use super::state_dict::StateDict;
use candle_core::{DType, Device, Tensor};
use std::io::{Read, Seek, SeekFrom};
use std::path::Path;

const EXPECTED: &str = "safetensors file";

/// An I/O error of the file at `path`.
fn io_error(path: &Path) -> impl Fn(std::io::Error) -> CheckpointError + '_ {
    move |e| CheckpointError::Io {
        path: path.to_path_buf(),
        source: e,
    }
}

/// "Not a readable safetensors file" at `path`, saying what is wrong.
fn format_error(path: &Path) -> impl Fn(String) -> CheckpointError + '_ {
    move |what| CheckpointError::Format {
        path: path.to_path_buf(),
        expected: EXPECTED,
        what,
    }
}

/// The header of an open safetensors file: its JSON object, its length `n` (the data start at
/// byte 8 + n) and the file's length.
fn read_header(
    f: &mut std::fs::File,
    path: &Path,
) -> Result<(serde_json::Map<String, serde_json::Value>, u64, u64), CheckpointError> {
    let (io, bad) = (io_error(path), format_error(path));
    let len = f.metadata().map_err(&io)?.len();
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
    f.read_exact(&mut header).map_err(&io)?;
    let header: serde_json::Value =
        serde_json::from_slice(&header).map_err(|e| bad(format!("header is not JSON ({e})")))?;
    match header {
        serde_json::Value::Object(obj) => Ok((obj, n, len)),
        _ => Err(bad("header is not a JSON object".into())),
    }
}

/// The `__metadata__` strings of a safetensors file (empty when it has none), read from its
/// header alone.
pub fn read_safetensors_metadata(
    path: &Path,
) -> Result<std::collections::BTreeMap<String, String>, CheckpointError> {
    let mut f = std::fs::File::open(path).map_err(io_error(path))?;
    let (header, _, _) = read_header(&mut f, path)?;
    let mut out = std::collections::BTreeMap::new();
    if let Some(serde_json::Value::Object(meta)) = header.get("__metadata__") {
        for (k, v) in meta {
            if let Some(v) = v.as_str() {
                out.insert(k.clone(), v.to_string());
            }
        }
    }
    Ok(out)
}

/// Writes `tensors` with `metadata` strings in the header, atomically (a temporary file and a
/// rename), so a failure leaves no partial file at `path`. The bytes come from candle's own
/// safetensors view of a tensor (any dtype, little-endian).
pub fn write_safetensors(
    path: &Path,
    tensors: &std::collections::BTreeMap<String, Tensor>,
    metadata: std::collections::HashMap<String, String>,
) -> Result<(), CheckpointError> {
    let out = safetensors::serialize(tensors.iter(), Some(metadata))
        .map_err(|e| format_error(path)(e.to_string()))?;
    crate::atomic_file::atomic_write(path, &out).map_err(io_error(path))
}

/// Read every tensor of a safetensors file, one tensor at a time (the whole file is never in
/// memory twice), checking the header and every tensor's extent first so that a truncated or
/// corrupt file gets a clear message; keys in name order, stored dtypes kept.
pub fn read_safetensors(path: &Path) -> Result<StateDict, CheckpointError> {
    let (io, bad) = (io_error(path), format_error(path));
    let mut f = std::fs::File::open(path).map_err(&io)?;
    let (header, n, len) = read_header(&mut f, path)?;
    let obj = &header;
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
        f.seek(SeekFrom::Start(8 + n + b)).map_err(&io)?;
        f.read_exact(&mut buf).map_err(&io)?;
        let t = Tensor::from_raw_buffer(&buf, dtype, &shape, &Device::Cpu)
            .map_err(CheckpointError::Candle)?;
        entries.push((name, t));
    }
    entries.sort_by(|a, b| a.0.cmp(&b.0));
    Ok(StateDict::new(entries, path.display().to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::{BTreeMap, HashMap};

    #[test]
    fn written_tensors_and_metadata_read_back() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("m.safetensors");
        let a = Tensor::arange(0f32, 6.0, &Device::Cpu)
            .unwrap()
            .reshape((2, 3))
            .unwrap();
        let b = a.to_dtype(DType::F16).unwrap();
        let tensors = BTreeMap::from([("a".to_string(), a.clone()), ("b".to_string(), b)]);
        let meta = HashMap::from([("k".to_string(), "{\"x\": 1}".to_string())]);
        write_safetensors(&path, &tensors, meta).unwrap();
        let names: Vec<_> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        assert_eq!(
            names,
            vec![std::ffi::OsString::from("m.safetensors")],
            "no temp left"
        );
        let back = read_safetensors_metadata(&path).unwrap();
        assert_eq!(back.get("k").map(String::as_str), Some("{\"x\": 1}"));
        let sd = read_safetensors(&path).unwrap();
        let got: Vec<f32> = sd
            .get("a")
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap();
        assert_eq!(got, vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0]);
        assert_eq!(sd.get("b").unwrap().dtype(), DType::F16);
        // A file without metadata has none; a non-safetensors file is a format error.
        let plain = dir.path().join("p.safetensors");
        candle_core::safetensors::save(&HashMap::from([("a".to_string(), a)]), &plain).unwrap();
        assert!(read_safetensors_metadata(&plain).unwrap().is_empty());
        let junk = dir.path().join("j.safetensors");
        std::fs::write(&junk, b"not a file").unwrap();
        assert!(read_safetensors_metadata(&junk).is_err());
    }
}
