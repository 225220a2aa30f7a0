//! The safetensors format's own rules, checked on a header before any tensor is read.
//!
//! A file is `u64 n` (little-endian), `n` bytes of JSON, then the data section. The rules
//! (those of the format's reference implementation):
//! - the header is at most [`MAX_HEADER_BYTES`] and fits in the file;
//! - it is a JSON object; `__metadata__`, when present, maps strings to strings;
//! - every other entry is a tensor with a known `dtype`, a `shape` of non-negative integers and
//!   `data_offsets` `[begin, end]` relative to the data section, `begin ≤ end`;
//! - a tensor's byte length (`end − begin`) is its element count × its dtype's size;
//! - the tensors, in offset order, cover the data section exactly: the first begins at 0, each
//!   begins where the previous ends (contiguous, not overlapping), the last ends at its end.
//!
//! A broken rule is one [`CheckpointError::Rule`] naming the file, the rule and the tensor.

use super::error::CheckpointError;
use candle_core::DType;
use std::collections::BTreeMap;
use std::path::Path;

/// The largest header accepted (the reference implementation's limit).
pub const MAX_HEADER_BYTES: u64 = 100_000_000;

const FORMAT: &str = "safetensors file";

pub const RULE_HEADER_SIZE: &str = "the header length is at most 100 MB and fits in the file";
pub const RULE_HEADER_JSON: &str = "the header is a JSON object";
pub const RULE_METADATA: &str = "__metadata__ maps strings to strings";
pub const RULE_ENTRY: &str = "every tensor has dtype, shape and data_offsets";
pub const RULE_DTYPE: &str = "the dtype is one the format defines";
pub const RULE_DTYPE_SUPPORTED: &str = "the dtype is one this reader supports";
pub const RULE_SHAPE_BYTES: &str = "a tensor's byte length equals its offsets' span";
pub const RULE_INSIDE: &str = "offsets lie inside the data section";
pub const RULE_CONTIGUOUS: &str = "tensors are contiguous and do not overlap";

/// One tensor's place in the data section (offsets relative to its start).
#[derive(Debug, Clone, PartialEq)]
pub struct TensorEntry {
    pub name: String,
    pub dtype: DType,
    pub shape: Vec<usize>,
    pub begin: u64,
    pub end: u64,
}

/// A header that obeys every rule: tensors in offset order, and the metadata strings.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckedHeader {
    pub tensors: Vec<TensorEntry>,
    pub metadata: BTreeMap<String, String>,
}

/// The error for a broken `rule` of the file at `path`.
pub fn rule_error(path: &Path, rule: &'static str, detail: String) -> CheckpointError {
    CheckpointError::Rule {
        path: path.to_path_buf(),
        format: FORMAT,
        rule,
        detail,
    }
}

/// Checks the header length `n` (the 8 bytes before it) against a file of `file_len` bytes.
pub fn check_header_len(path: &Path, n: u64, file_len: u64) -> Result<(), CheckpointError> {
    if n > MAX_HEADER_BYTES || n > file_len.saturating_sub(8) {
        return Err(rule_error(
            path,
            RULE_HEADER_SIZE,
            format!("the header claims {n} bytes in a {file_len}-byte file"),
        ));
    }
    Ok(())
}

/// The dtype named `s`: `Ok(Some)` when this reader can hold it, `Ok(None)` when the format
/// defines it but candle has no such type, `Err` when the format does not define it.
fn dtype_of(s: &str) -> Result<Option<DType>, ()> {
    Ok(Some(match s {
        "F32" => DType::F32,
        "F16" => DType::F16,
        "BF16" => DType::BF16,
        "F64" => DType::F64,
        "I64" => DType::I64,
        "I32" => DType::I32,
        "U32" => DType::U32,
        "U8" => DType::U8,
        "BOOL" | "I8" | "I16" | "U16" | "U64" | "F8_E5M2" | "F8_E4M3" | "F8_E8M0" | "F6_E2M3"
        | "F6_E3M2" | "F4" | "C64" => return Ok(None),
        _ => return Err(()),
    }))
}

/// Parses and checks the header `json` of a file whose data section has `data_len` bytes.
pub fn check_header(
    path: &Path,
    json: &[u8],
    data_len: u64,
) -> Result<CheckedHeader, CheckpointError> {
    let bad = |rule, detail| rule_error(path, rule, detail);
    let header: serde_json::Value = serde_json::from_slice(json)
        .map_err(|e| bad(RULE_HEADER_JSON, format!("not JSON: {e}")))?;
    let serde_json::Value::Object(obj) = header else {
        return Err(bad(RULE_HEADER_JSON, "the JSON is not an object".into()));
    };
    let mut metadata = BTreeMap::new();
    let mut tensors = Vec::with_capacity(obj.len());
    for (name, info) in &obj {
        if name == "__metadata__" {
            let serde_json::Value::Object(meta) = info else {
                return Err(bad(RULE_METADATA, "__metadata__ is not an object".into()));
            };
            for (k, v) in meta {
                let Some(v) = v.as_str() else {
                    return Err(bad(
                        RULE_METADATA,
                        format!("__metadata__.{k} is not a string"),
                    ));
                };
                metadata.insert(k.clone(), v.to_string());
            }
            continue;
        }
        tensors.push(check_entry(path, name, info)?);
    }
    tensors.sort_by(|a, b| (a.begin, a.end, &a.name).cmp(&(b.begin, b.end, &b.name)));
    let mut at = 0u64;
    for t in &tensors {
        if t.end > data_len {
            return Err(bad(
                RULE_INSIDE,
                format!(
                    "tensor `{}` ends at byte {} of a {data_len}-byte data section (is the file truncated?)",
                    t.name, t.end
                ),
            ));
        }
        if t.begin != at {
            let what = if t.begin < at {
                "overlaps"
            } else {
                "leaves a gap before"
            };
            return Err(bad(
                RULE_CONTIGUOUS,
                format!(
                    "tensor `{}` begins at byte {} but the tensors before it end at byte {at}: it {what} them",
                    t.name, t.begin
                ),
            ));
        }
        at = t.end;
    }
    if at != data_len {
        return Err(bad(
            RULE_CONTIGUOUS,
            format!("the tensors end at byte {at} of a {data_len}-byte data section"),
        ));
    }
    Ok(CheckedHeader { tensors, metadata })
}

/// One tensor entry of the header, checked on its own.
fn check_entry(
    path: &Path,
    name: &str,
    info: &serde_json::Value,
) -> Result<TensorEntry, CheckpointError> {
    let bad = |rule, detail: String| rule_error(path, rule, format!("tensor `{name}`: {detail}"));
    let (Some(dtype), Some(shape), Some(off)) = (
        info.get("dtype").and_then(|v| v.as_str()),
        info.get("shape").and_then(|v| v.as_array()),
        info.get("data_offsets").and_then(|v| v.as_array()),
    ) else {
        return Err(bad(
            RULE_ENTRY,
            "needs a string `dtype`, a list `shape` and a list `data_offsets`".into(),
        ));
    };
    let dtype = match dtype_of(dtype) {
        Ok(Some(d)) => d,
        Ok(None) => return Err(bad(RULE_DTYPE_SUPPORTED, format!("dtype {dtype}"))),
        Err(()) => return Err(bad(RULE_DTYPE, format!("unknown dtype {dtype:?}"))),
    };
    let shape: Vec<usize> = shape
        .iter()
        .map(|v| v.as_u64().and_then(|x| usize::try_from(x).ok()))
        .collect::<Option<_>>()
        .ok_or_else(|| {
            bad(
                RULE_ENTRY,
                "shape is not a list of non-negative integers".into(),
            )
        })?;
    let (begin, end) = match off.as_slice() {
        [b, e] => match (b.as_u64(), e.as_u64()) {
            (Some(b), Some(e)) if b <= e => (b, e),
            _ => {
                return Err(bad(
                    RULE_ENTRY,
                    format!("data_offsets {off:?} are not two increasing integers"),
                ))
            }
        },
        _ => return Err(bad(RULE_ENTRY, "data_offsets is not [begin, end]".into())),
    };
    let bytes = shape
        .iter()
        .try_fold(dtype.size_in_bytes() as u64, |n, &d| {
            n.checked_mul(d as u64)
        });
    if bytes != Some(end - begin) {
        return Err(bad(
            RULE_SHAPE_BYTES,
            format!(
                "shape {shape:?} of {dtype:?} needs {} bytes, the offsets span {}",
                bytes.map_or("more than 2^64".to_string(), |b| b.to_string()),
                end - begin
            ),
        ));
    }
    Ok(TensorEntry {
        name: name.to_string(),
        dtype,
        shape,
        begin,
        end,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn check(json: &str, data_len: u64) -> Result<CheckedHeader, CheckpointError> {
        check_header(Path::new("x.safetensors"), json.as_bytes(), data_len)
    }

    fn rule_of(r: Result<CheckedHeader, CheckpointError>) -> &'static str {
        match r {
            Err(CheckpointError::Rule { rule, .. }) => rule,
            other => panic!("expected a rule error, got {other:?}"),
        }
    }

    #[test]
    fn a_valid_header_passes_in_offset_order() {
        let h = check(
            r#"{"__metadata__":{"k":"v"},
                "b":{"dtype":"F32","shape":[2],"data_offsets":[0,8]},
                "a":{"dtype":"U8","shape":[1,3],"data_offsets":[8,11]},
                "z":{"dtype":"F16","shape":[0],"data_offsets":[11,11]}}"#,
            11,
        )
        .unwrap();
        let names: Vec<_> = h.tensors.iter().map(|t| t.name.as_str()).collect();
        assert_eq!(names, ["b", "a", "z"]);
        assert_eq!(h.metadata["k"], "v");
    }

    #[test]
    fn each_rule_is_named() {
        let t = |d: &str, s: &str, o: &str| {
            format!(r#"{{"t":{{"dtype":"{d}","shape":{s},"data_offsets":{o}}}}}"#)
        };
        assert_eq!(rule_of(check("[1]", 0)), RULE_HEADER_JSON);
        assert_eq!(rule_of(check("{", 0)), RULE_HEADER_JSON);
        assert_eq!(
            rule_of(check(r#"{"__metadata__":{"a":1}}"#, 0)),
            RULE_METADATA
        );
        assert_eq!(rule_of(check(r#"{"t":{"dtype":"F32"}}"#, 0)), RULE_ENTRY);
        assert_eq!(rule_of(check(&t("Q7", "[1]", "[0,4]"), 4)), RULE_DTYPE);
        assert_eq!(
            rule_of(check(&t("I8", "[1]", "[0,1]"), 1)),
            RULE_DTYPE_SUPPORTED
        );
        assert_eq!(
            rule_of(check(&t("F32", "[2]", "[0,4]"), 4)),
            RULE_SHAPE_BYTES
        );
        assert_eq!(
            rule_of(check(&t("F32", "[4294967296,4294967296]", "[0,4]"), 4)),
            RULE_SHAPE_BYTES
        );
        assert_eq!(rule_of(check(&t("F32", "[1]", "[4,0]"), 4)), RULE_ENTRY);
        assert_eq!(rule_of(check(&t("F32", "[1]", "[0,4]"), 2)), RULE_INSIDE);
        assert_eq!(
            rule_of(check(&t("F32", "[1]", "[4,8]"), 8)),
            RULE_CONTIGUOUS
        );
        assert_eq!(
            rule_of(check(&t("F32", "[1]", "[0,4]"), 8)),
            RULE_CONTIGUOUS
        );
        let overlap = r#"{"a":{"dtype":"F32","shape":[2],"data_offsets":[0,8]},
                          "b":{"dtype":"F32","shape":[1],"data_offsets":[4,8]}}"#;
        let e = check(overlap, 8).unwrap_err().to_string();
        assert!(e.contains("x.safetensors") && e.contains("overlaps"), "{e}");
        assert_eq!(
            rule_of(Err(check_header_len(
                Path::new("x"),
                200_000_000,
                300_000_000
            )
            .unwrap_err())),
            RULE_HEADER_SIZE
        );
    }
}
