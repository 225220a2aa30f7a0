//! safetensors files (a CLIP directory's `model.safetensors`, converted checkpoints, bundles).

use super::error::CheckpointError;
use super::safetensors_rules::{check_header, check_header_len, CheckedHeader};
use super::state_dict::StateDict;
use candle_core::{Device, Tensor};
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

/// The checked header of a safetensors file of `len` bytes read from `f` (at its start), and
/// the header's length `n` (the data start at byte 8 + n).
fn read_header<R: Read>(
    f: &mut R,
    len: u64,
    path: &Path,
) -> Result<(CheckedHeader, u64), CheckpointError> {
    let (io, bad) = (io_error(path), format_error(path));
    let mut n8 = [0u8; 8];
    f.read_exact(&mut n8).map_err(|_| {
        bad(format!(
            "only {len} bytes, no header (is the file complete?)"
        ))
    })?;
    let n = u64::from_le_bytes(n8);
    check_header_len(path, n, len)?;
    let mut header = vec![0u8; n as usize];
    f.read_exact(&mut header).map_err(&io)?;
    let checked = check_header(path, &header, len - 8 - n)?;
    Ok((checked, n))
}

/// The `__metadata__` strings of a safetensors file (empty when it has none), read from its
/// header alone.
pub fn read_safetensors_metadata(
    path: &Path,
) -> Result<std::collections::BTreeMap<String, String>, CheckpointError> {
    let mut f = std::fs::File::open(path).map_err(io_error(path))?;
    let len = f.metadata().map_err(io_error(path))?.len();
    let (header, _) = read_header(&mut f, len, path)?;
    Ok(header.metadata)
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
    // Sorted header keys: the same tensors and metadata give the same bytes in every run.
    let out = super::canonical_safetensors(out);
    crate::atomic_file::atomic_write(path, &out).map_err(io_error(path))
}

/// Read every tensor of a safetensors file, one tensor at a time (the whole file is never in
/// memory twice), checking the header against the format's rules first
/// ([`super::safetensors_rules`]) so that a truncated or corrupt file gets a clear message;
/// keys in name order, stored dtypes kept.
pub fn read_safetensors(path: &Path) -> Result<StateDict, CheckpointError> {
    let io = io_error(path);
    let mut f = std::fs::File::open(path).map_err(&io)?;
    let len = f.metadata().map_err(&io)?.len();
    read_safetensors_from(&mut f, len, path)
}

/// [`read_safetensors`] on any seekable source of `len` bytes; `path` names it in errors.
pub fn read_safetensors_from<R: Read + Seek>(
    f: &mut R,
    len: u64,
    path: &Path,
) -> Result<StateDict, CheckpointError> {
    let io = io_error(path);
    f.seek(SeekFrom::Start(0)).map_err(&io)?;
    let (header, n) = read_header(f, len, path)?;
    let mut entries = Vec::with_capacity(header.tensors.len());
    let mut buf = Vec::new();
    for t in header.tensors {
        // The rules guarantee end - begin bytes inside the file.
        buf.resize((t.end - t.begin) as usize, 0);
        f.seek(SeekFrom::Start(8 + n + t.begin)).map_err(&io)?;
        f.read_exact(&mut buf).map_err(&io)?;
        let tensor = Tensor::from_raw_buffer(&buf, t.dtype, &t.shape, &Device::Cpu)
            .map_err(CheckpointError::Candle)?;
        entries.push((t.name, tensor));
    }
    entries.sort_by(|a, b| a.0.cmp(&b.0));
    Ok(StateDict::new(entries, path.display().to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::{BTreeMap, HashMap};

    use candle_core::DType;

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
