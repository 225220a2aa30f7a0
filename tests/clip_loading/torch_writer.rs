//! A minimal `torch.save` writer for tests: a protocol-2 pickle of
//! `{"epoch": 3, "lr": 1e-4, "name": "...", "state_dict": OrderedDict(key → tensor)}` and one
//! zip entry per storage, in the torch 1.x layout (`archive/...`) or the current one
//! (`<stem>/...`, `.format_version`, `byteorder`).

use std::io::Write;

/// One tensor: a view `(offset, shape, strides)` into storage `storage` (index into storages).
pub struct View {
    pub key: String,
    pub storage: usize,
    pub offset: usize,
    pub shape: Vec<usize>,
    pub strides: Vec<usize>,
}

/// A storage: torch class name (`FloatStorage`, `HalfStorage`, `LongStorage`) and raw bytes.
pub struct Storage {
    pub class: &'static str,
    pub elem_size: usize,
    pub bytes: Vec<u8>,
}

fn unicode(p: &mut Vec<u8>, s: &str) {
    p.push(b'X');
    p.extend((s.len() as u32).to_le_bytes());
    p.extend(s.as_bytes());
}

fn int(p: &mut Vec<u8>, v: usize) {
    p.push(b'J');
    p.extend((v as i32).to_le_bytes());
}

fn global(p: &mut Vec<u8>, module: &str, name: &str) {
    p.push(b'c');
    p.extend(module.as_bytes());
    p.push(b'\n');
    p.extend(name.as_bytes());
    p.push(b'\n');
}

fn int_tuple(p: &mut Vec<u8>, v: &[usize]) {
    p.push(b'(');
    for &x in v {
        int(p, x);
    }
    p.push(b't');
}

/// The pickle bytes (`data.pkl`).
pub fn pickle(views: &[View], storages: &[Storage]) -> Vec<u8> {
    let mut p = vec![0x80, 2, b'}', b'('];
    unicode(&mut p, "epoch");
    int(&mut p, 3);
    unicode(&mut p, "lr");
    p.push(b'G');
    p.extend(1e-4f64.to_be_bytes());
    unicode(&mut p, "name");
    unicode(&mut p, "tiny test checkpoint");
    unicode(&mut p, "flags");
    p.extend([b']', b'(', 0x88, 0x89, b'N', b'e']); // [True, False, None]
    unicode(&mut p, "state_dict");
    global(&mut p, "collections", "OrderedDict");
    p.extend([b')', b'R', b'(']);
    for v in views {
        unicode(&mut p, &v.key);
        global(&mut p, "torch._utils", "_rebuild_tensor_v2");
        p.push(b'(');
        // persistent id: ("storage", class, key, location, numel)
        p.push(b'(');
        unicode(&mut p, "storage");
        global(&mut p, "torch", storages[v.storage].class);
        unicode(&mut p, &v.storage.to_string());
        unicode(&mut p, "cpu");
        let s = &storages[v.storage];
        int(&mut p, s.bytes.len() / s.elem_size);
        p.extend([b't', b'Q']);
        int(&mut p, v.offset);
        int_tuple(&mut p, &v.shape);
        int_tuple(&mut p, &v.strides);
        p.push(0x89); // requires_grad False
        global(&mut p, "collections", "OrderedDict");
        p.extend([b')', b'R', b't', b'R']);
    }
    p.extend([b'u', b'u', b'.']);
    p
}

/// Write the checkpoint zip (`new_layout`: entries under `stem/` plus the newer metadata).
pub fn write(
    path: &std::path::Path,
    views: &[View],
    storages: &[Storage],
    new_layout: bool,
) -> std::io::Result<()> {
    let stem = if new_layout {
        path.file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "archive".into())
    } else {
        "archive".to_string()
    };
    let file = std::fs::File::create(path)?;
    let mut zip = zip::ZipWriter::new(file);
    let opts =
        zip::write::SimpleFileOptions::default().compression_method(zip::CompressionMethod::Stored);
    let entry = |zip: &mut zip::ZipWriter<std::fs::File>, name: String, data: &[u8]| {
        zip.start_file(name, opts).map_err(std::io::Error::other)?;
        zip.write_all(data)
    };
    entry(
        &mut zip,
        format!("{stem}/data.pkl"),
        &pickle(views, storages),
    )?;
    if new_layout {
        entry(&mut zip, format!("{stem}/.format_version"), b"1")?;
        entry(&mut zip, format!("{stem}/byteorder"), b"little")?;
    }
    for (i, s) in storages.iter().enumerate() {
        entry(&mut zip, format!("{stem}/data/{i}"), &s.bytes)?;
    }
    entry(&mut zip, format!("{stem}/version"), b"3\n")?;
    zip.finish().map_err(std::io::Error::other)?;
    Ok(())
}

/// f32 storage bytes.
pub fn f32_storage(v: &[f32]) -> Storage {
    Storage {
        class: "FloatStorage",
        elem_size: 4,
        bytes: v.iter().flat_map(|x| x.to_le_bytes()).collect(),
    }
}

/// f16 storage bytes.
pub fn f16_storage(v: &[f32]) -> Storage {
    Storage {
        class: "HalfStorage",
        elem_size: 2,
        bytes: v
            .iter()
            .flat_map(|x| half::f16::from_f32(*x).to_le_bytes())
            .collect(),
    }
}

/// i64 storage bytes.
pub fn i64_storage(v: &[i64]) -> Storage {
    Storage {
        class: "LongStorage",
        elem_size: 8,
        bytes: v.iter().flat_map(|x| x.to_le_bytes()).collect(),
    }
}

/// Row-major strides of a shape.
pub fn contiguous_strides(shape: &[usize]) -> Vec<usize> {
    let mut s = vec![1; shape.len()];
    for i in (0..shape.len().saturating_sub(1)).rev() {
        s[i] = s[i + 1] * shape[i + 1];
    }
    s
}
