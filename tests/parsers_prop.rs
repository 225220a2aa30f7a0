//! Bounded property tests over the parsers the fuzz targets cover (`fuzz/`): a few thousand
//! generated inputs in all, well under a minute. Arbitrary input gives a value or an error,
//! never a panic; valid files read back exactly; a valid file broken in one place is refused
//! with the rule it breaks.

use cliport::checkpoint::safetensors_rules::{RULE_CONTIGUOUS, RULE_INSIDE, RULE_SHAPE_BYTES};
use cliport::checkpoint::{read_safetensors_from, read_torch_zip_from, CheckpointError};
use cliport::clip::{ClipTokenizer, CONTEXT_LENGTH};
use cliport::data::parse_episode;
use cliport::eval::PromptFile;
use cliport::tasks::VariantConfig;
use proptest::prelude::*;
use std::io::Cursor;
use std::path::Path;
use std::sync::OnceLock;

fn config(cases: u32) -> ProptestConfig {
    ProptestConfig {
        cases,
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

fn read_st(bytes: &[u8]) -> Result<cliport::checkpoint::StateDict, CheckpointError> {
    read_safetensors_from(
        &mut Cursor::new(bytes),
        bytes.len() as u64,
        Path::new("p.safetensors"),
    )
}

/// A safetensors file of `tensors` (name, dims, f32 values) with our header layout.
fn safetensors_file(tensors: &[(String, Vec<usize>)]) -> (Vec<u8>, String) {
    let mut header = serde_json::Map::new();
    let mut data = Vec::new();
    for (i, (name, dims)) in tensors.iter().enumerate() {
        let n: usize = dims.iter().product();
        let begin = data.len();
        data.extend((0..n).flat_map(|k| ((i * 100 + k) as f32).to_le_bytes()));
        header.insert(
            name.clone(),
            serde_json::json!({"dtype": "F32", "shape": dims, "data_offsets": [begin, data.len()]}),
        );
    }
    let json = serde_json::Value::Object(header).to_string();
    let mut out = (json.len() as u64).to_le_bytes().to_vec();
    out.extend(json.as_bytes());
    out.extend(data);
    (out, json)
}

fn tensors() -> impl Strategy<Value = Vec<(String, Vec<usize>)>> {
    prop::collection::btree_map("[a-z]{1,6}", prop::collection::vec(0usize..5, 0..3), 1..5)
        .prop_map(|m| m.into_iter().collect())
}

fn tokenizer() -> &'static ClipTokenizer {
    static TOK: OnceLock<ClipTokenizer> = OnceLock::new();
    TOK.get_or_init(|| ClipTokenizer::bundled().unwrap())
}

proptest! {
    #![proptest_config(config(512))]

    #[test]
    fn arbitrary_bytes_never_panic_the_safetensors_reader(bytes in prop::collection::vec(any::<u8>(), 0..512)) {
        let _ = read_st(&bytes);
    }

    #[test]
    fn arbitrary_headers_never_panic_the_safetensors_reader(json in "\\{(\"[a-z]\":\\{\"dtype\":\"(F32|U8|I64|X)\",\"shape\":\\[[0-9,]{0,12}\\],\"data_offsets\":\\[[0-9,]{0,12}\\]\\},?){0,3}\\}", data in prop::collection::vec(any::<u8>(), 0..64)) {
        let mut bytes = (json.len() as u64).to_le_bytes().to_vec();
        bytes.extend(json.as_bytes());
        bytes.extend(data);
        let _ = read_st(&bytes);
    }

    #[test]
    fn valid_safetensors_read_back_and_truncations_are_refused(t in tensors(), cut in 1usize..64) {
        let (bytes, _) = safetensors_file(&t);
        let sd = read_st(&bytes).unwrap();
        prop_assert_eq!(sd.len(), t.len());
        for (i, (name, dims)) in t.iter().enumerate() {
            let got = sd.get(name).unwrap();
            prop_assert_eq!(got.dims(), dims.as_slice());
            let v: Vec<f32> = got.flatten_all().unwrap().to_vec1().unwrap();
            let want: Vec<f32> = (0..v.len()).map(|k| (i * 100 + k) as f32).collect();
            prop_assert_eq!(v, want);
        }
        let data_bytes: usize = t.iter().map(|(_, d)| d.iter().product::<usize>() * 4).sum();
        if data_bytes > 0 {
            let short = &bytes[..bytes.len() - cut.min(data_bytes)];
            let e = read_st(short).unwrap_err();
            let rule = match &e { CheckpointError::Rule { rule, .. } => *rule, _ => "" };
            prop_assert!(rule == RULE_INSIDE || rule == RULE_CONTIGUOUS, "{}", e);
            prop_assert!(e.to_string().contains("p.safetensors"));
        }
    }

    #[test]
    fn a_shape_that_disagrees_with_its_offsets_names_the_rule(t in tensors(), extra in 1usize..4) {
        let (_, json) = safetensors_file(&t);
        let mut header: serde_json::Value = serde_json::from_str(&json).unwrap();
        let (name, dims) = &t[0];
        let mut wrong = dims.clone();
        wrong.push(extra + 1);
        if dims.iter().product::<usize>() == 0 { return Ok(()); }
        header[name]["shape"] = serde_json::json!(wrong);
        let json = header.to_string();
        let (bytes, _) = safetensors_file(&t);
        let data = &bytes[8 + safetensors_file(&t).1.len()..];
        let mut broken = (json.len() as u64).to_le_bytes().to_vec();
        broken.extend(json.as_bytes());
        broken.extend(data);
        match read_st(&broken) {
            Err(CheckpointError::Rule { rule, .. }) => prop_assert_eq!(rule, RULE_SHAPE_BYTES),
            other => prop_assert!(false, "expected a rule error, got {:?}", other),
        }
    }
}

/// A zip holding `data.pkl` (and nothing else) with `pickle` in it.
fn zip_with_pickle(pickle: &[u8]) -> Vec<u8> {
    use std::io::Write;
    let mut out = Cursor::new(Vec::new());
    {
        let mut z = zip::ZipWriter::new(&mut out);
        let opts = zip::write::SimpleFileOptions::default()
            .compression_method(zip::CompressionMethod::Stored);
        z.start_file("archive/data.pkl", opts).unwrap();
        z.write_all(pickle).unwrap();
        z.finish().unwrap();
    }
    out.into_inner()
}

/// Opcodes of the subset and a few of their argument bytes.
fn pickle_ops() -> impl Strategy<Value = Vec<u8>> {
    let op = prop::sample::select(
        b"\x80cqr)R(XJtQKM\x85\x86\x87\x88\x89NhjsU}db.\x81]Gae\x8a\x8c\x94\x95".to_vec(),
    );
    prop::collection::vec((op, prop::collection::vec(any::<u8>(), 0..3)), 0..64).prop_map(|v| {
        v.into_iter()
            .flat_map(|(o, a)| std::iter::once(o).chain(a))
            .collect()
    })
}

proptest! {
    #![proptest_config(config(512))]

    #[test]
    fn arbitrary_pickles_never_panic_the_torch_reader(pickle in pickle_ops()) {
        let _ = read_torch_zip_from(Cursor::new(zip_with_pickle(&pickle)), Path::new("p.ckpt"));
    }

    #[test]
    fn corrupted_checkpoints_never_panic_the_torch_reader(flips in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8)) {
        static CKPT: OnceLock<Vec<u8>> = OnceLock::new();
        let ckpt = CKPT.get_or_init(|| std::fs::read("fuzz/seeds/torch_zip/sample-lightning.ckpt").unwrap());
        let mut bytes = ckpt.clone();
        for (i, b) in flips {
            let i = i.index(bytes.len());
            bytes[i] = b;
        }
        let _ = read_torch_zip_from(Cursor::new(bytes), Path::new("p.ckpt"));
    }

    #[test]
    fn arbitrary_bytes_never_panic_the_episode_reader(bytes in prop::collection::vec(any::<u8>(), 0..512)) {
        let _ = parse_episode(Path::new("e.safetensors"), &bytes);
    }

    #[test]
    fn truncated_episodes_are_refused_naming_the_file(cut in 1usize..2000) {
        static EP: OnceLock<Vec<u8>> = OnceLock::new();
        let ep = EP.get_or_init(|| std::fs::read("fuzz/seeds/episode_file/small-grid-1").unwrap());
        let short = &ep[..ep.len().saturating_sub(cut)];
        let e = parse_episode(Path::new("e.safetensors"), short).unwrap_err().to_string();
        prop_assert!(e.contains("e.safetensors"), "{}", e);
    }
}

proptest! {
    #![proptest_config(config(256))]

    #[test]
    fn any_text_tokenizes_to_77_ids_or_an_error(text in "\\PC{0,120}") {
        if let Ok((ids, _)) = tokenizer().encode_truncated(&text) {
            prop_assert_eq!(ids.len(), CONTEXT_LENGTH);
        }
    }

    #[test]
    fn any_text_is_a_prompt_file_or_an_error_naming_it(text in "([a-z {}#]{0,30}\n){0,6}") {
        match PromptFile::parse(Path::new("p.txt"), &text) {
            Ok(f) => prop_assert!(!f.templates.is_empty()),
            Err(e) => prop_assert!(e.to_string().contains("p.txt"), "{}", e),
        }
    }

    #[test]
    fn edited_task_files_parse_or_name_the_file(line in 0usize..40, junk in "[a-z0-9=\\[\\]\" .{}-]{0,20}") {
        let text = include_str!("../tasks/put-block-in-bowl-seen-colors.toml");
        let mut lines: Vec<&str> = text.lines().collect();
        let at = line % lines.len();
        lines[at] = &junk;
        if let Err(e) = VariantConfig::parse("t.toml", &lines.join("\n")) {
            prop_assert!(e.to_string().contains("t.toml"), "{}", e);
        }
    }
}
