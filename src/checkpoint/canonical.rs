//! Byte-reproducible safetensors files. The `safetensors` crate writes the header's
//! `__metadata__` from a `HashMap`, so two runs writing the same tensors and metadata give
//! different bytes (the order of the metadata keys changes from process to process). Here the
//! header is rewritten with every key sorted, padded as before; the data section is unchanged
//! (its offsets are relative to the data's start, so they stay right).

use std::collections::BTreeMap;

/// `bytes` (a serialized safetensors file) with its header's keys sorted. A file whose header
/// cannot be parsed is returned unchanged (the readers report it).
pub fn canonical_safetensors(bytes: Vec<u8>) -> Vec<u8> {
    let Some(n) = bytes
        .get(..8)
        .and_then(|b| b.try_into().ok())
        .map(u64::from_le_bytes)
        .and_then(|n| usize::try_from(n).ok())
        .filter(|&n| n <= bytes.len() - 8)
    else {
        return bytes;
    };
    let Ok(header) =
        serde_json::from_slice::<BTreeMap<String, serde_json::Value>>(&bytes[8..8 + n])
    else {
        return bytes;
    };
    let Ok(mut json) = serde_json::to_vec(&sorted(header)) else {
        return bytes;
    };
    // The format pads the header with spaces to a multiple of 8 bytes.
    json.resize(json.len().div_ceil(8) * 8, b' ');
    let mut out = Vec::with_capacity(8 + json.len() + bytes.len() - 8 - n);
    out.extend((json.len() as u64).to_le_bytes());
    out.extend(json);
    out.extend(&bytes[8 + n..]);
    out
}

/// Objects at every level with sorted keys (a `BTreeMap` serializes in key order whatever
/// `serde_json`'s features).
fn sorted(map: BTreeMap<String, serde_json::Value>) -> BTreeMap<String, SortedValue> {
    map.into_iter().map(|(k, v)| (k, SortedValue(v))).collect()
}

struct SortedValue(serde_json::Value);

impl serde::Serialize for SortedValue {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match &self.0 {
            serde_json::Value::Object(m) => {
                let m: BTreeMap<&String, SortedValue> =
                    m.iter().map(|(k, v)| (k, SortedValue(v.clone()))).collect();
                m.serialize(s)
            }
            v => v.serialize(s),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metadata_order_no_longer_changes_the_bytes() {
        let data = [1u8, 2, 3, 4];
        let view =
            safetensors::tensor::TensorView::new(safetensors::Dtype::U8, vec![4], &data).unwrap();
        let mut files = Vec::new();
        for order in [["a", "b", "c", "d"], ["d", "c", "b", "a"]] {
            let meta: std::collections::HashMap<String, String> =
                order.iter().map(|k| (k.to_string(), k.repeat(3))).collect();
            let bytes = safetensors::serialize([("t", view.clone())], Some(meta)).unwrap();
            files.push(canonical_safetensors(bytes));
        }
        assert_eq!(files[0], files[1]);
        let st = safetensors::SafeTensors::deserialize(&files[0]).unwrap();
        assert_eq!(st.tensor("t").unwrap().data(), &data);
        assert_eq!((files[0].len() - 8 - 4) % 8, 0, "header padded to 8 bytes");
        assert_eq!(canonical_safetensors(b"junk".to_vec()), b"junk");
    }
}
