//! A strict reader of the one `.npy` layout depth images come in: 2-D float32, little-endian
//! (`'<f4'`), C order. Anything else is refused with the reason.

use super::error::CameraError;
use std::path::Path;

const MAGIC: &[u8] = b"\x93NUMPY";

/// A 2-D float32 array: `rows × cols` values, row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct NpyF32 {
    pub rows: usize,
    pub cols: usize,
    pub data: Vec<f32>,
}

/// Reads a 2-D `'<f4'` C-order `.npy` file.
pub fn read_npy_f32(path: &Path) -> Result<NpyF32, CameraError> {
    let bytes = std::fs::read(path).map_err(|source| CameraError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    parse_npy_f32(&bytes).map_err(|detail| CameraError::Image {
        path: path.to_path_buf(),
        detail,
    })
}

/// Parses the bytes of a 2-D `'<f4'` C-order `.npy` file.
pub fn parse_npy_f32(bytes: &[u8]) -> Result<NpyF32, String> {
    if bytes.len() < 10 || &bytes[..6] != MAGIC {
        return Err("not a .npy file (no \\x93NUMPY magic)".into());
    }
    let (major, minor) = (bytes[6], bytes[7]);
    let (header_len, start) = match major {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10usize),
        2 | 3 if bytes.len() >= 12 => (
            u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
            12,
        ),
        _ => {
            return Err(format!(
                ".npy format version {major}.{minor} is not supported"
            ))
        }
    };
    let end = start
        .checked_add(header_len)
        .filter(|&e| e <= bytes.len())
        .ok_or("the .npy header runs past the end of the file")?;
    let header = std::str::from_utf8(&bytes[start..end])
        .map_err(|_| "the .npy header is not text".to_string())?;
    let fields = parse_header(header)?;
    let get = |key: &str| {
        fields
            .iter()
            .find(|(k, _)| k == key)
            .map(|(_, v)| v.as_str())
            .ok_or_else(|| format!("the .npy header has no `{key}`"))
    };
    let descr = get("descr")?;
    if descr != "'<f4'" {
        return Err(format!(
            "dtype {descr}: expected little-endian float32 ('<f4'), depth in metres"
        ));
    }
    match get("fortran_order")? {
        "False" => {}
        "True" => return Err("Fortran-order arrays are not supported (save in C order)".into()),
        other => return Err(format!("fortran_order {other} is neither True nor False")),
    }
    let shape = get("shape")?;
    let dims: Vec<usize> = shape
        .trim_start_matches('(')
        .trim_end_matches(')')
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<usize>().map_err(|_| format!("bad shape {shape}")))
        .collect::<Result<_, _>>()?;
    let [rows, cols] = dims[..] else {
        return Err(format!(
            "shape {shape}: expected a 2-D array (rows, columns)"
        ));
    };
    let data = &bytes[end..];
    let want = rows
        .checked_mul(cols)
        .and_then(|n| n.checked_mul(4))
        .ok_or_else(|| format!("shape {shape} is too large"))?;
    if data.len() != want {
        return Err(format!(
            "shape {shape} needs {want} bytes of data, the file holds {}",
            data.len()
        ));
    }
    let data = data
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    Ok(NpyF32 { rows, cols, data })
}

/// The header dict `{'key': value, …}` as (key, value text) pairs; values are quoted strings,
/// words (True/False) or tuples.
fn parse_header(header: &str) -> Result<Vec<(String, String)>, String> {
    let bad = || format!("the .npy header is not a dict: {}", header.trim());
    let body = header
        .trim()
        .strip_prefix('{')
        .and_then(|s| s.strip_suffix('}'))
        .ok_or_else(bad)?;
    let mut out = Vec::new();
    let mut rest = body.trim_start();
    while !rest.is_empty() {
        let quote = rest.chars().next().ok_or_else(bad)?;
        if quote != '\'' && quote != '"' {
            return Err(bad());
        }
        let close = rest[1..].find(quote).ok_or_else(bad)? + 1;
        let key = rest[1..close].to_string();
        rest = rest[close + 1..].trim_start();
        rest = rest.strip_prefix(':').ok_or_else(bad)?.trim_start();
        let value_end = match rest.chars().next() {
            Some(q @ ('\'' | '"')) => rest[1..].find(q).ok_or_else(bad)? + 2,
            Some('(') => rest.find(')').ok_or_else(bad)? + 1,
            Some(_) => rest.find(',').unwrap_or(rest.len()),
            None => return Err(bad()),
        };
        out.push((key, rest[..value_end].trim().to_string()));
        rest = rest[value_end..].trim_start();
        rest = rest.strip_prefix(',').unwrap_or(rest).trim_start();
    }
    Ok(out)
}

/// The bytes of a 2-D `'<f4'` `.npy` file (version 1.0) holding `data` (`rows × cols`).
pub fn npy_f32_bytes(rows: usize, cols: usize, data: &[f32]) -> Vec<u8> {
    let mut header =
        format!("{{'descr': '<f4', 'fortran_order': False, 'shape': ({rows}, {cols}), }}");
    // Magic (6) + version (2) + length (2) + header + newline, padded to 64 bytes.
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut out = Vec::with_capacity(10 + header.len() + data.len() * 4);
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&[1, 0]);
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for v in data {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_and_refuses_other_layouts() {
        let bytes = npy_f32_bytes(2, 3, &[0.0, 1.0, 2.0, 3.0, 4.0, 5.5]);
        let a = parse_npy_f32(&bytes).unwrap();
        assert_eq!((a.rows, a.cols), (2, 3));
        assert_eq!(a.data[5], 5.5);
        // Header edits of the same length (the bytes are not all text).
        let swap = |from: &str, to: &str| {
            assert_eq!(from.len(), to.len());
            let mut b = bytes.clone();
            let at = b
                .windows(from.len())
                .position(|w| w == from.as_bytes())
                .unwrap();
            b[at..at + to.len()].copy_from_slice(to.as_bytes());
            parse_npy_f32(&b)
        };
        assert!(swap("<f4", ">f4").unwrap_err().contains("'<f4'"));
        assert!(swap("<f4", "<f8").unwrap_err().contains("float32"));
        assert!(swap("False", "True ").unwrap_err().contains("Fortran"));
        assert!(swap("(2, 3)", "(6,)  ").unwrap_err().contains("2-D"));
        assert!(parse_npy_f32(&bytes[..bytes.len() - 4])
            .unwrap_err()
            .contains("bytes of data"));
        assert!(parse_npy_f32(b"PK\x03\x04 not npy").is_err());
    }
}
