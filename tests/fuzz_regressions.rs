//! Every committed fuzz input (`fuzz/corpus/<target>/`, and the crash inputs in
//! `fuzz/regressions/<target>/`) replayed through the code its fuzz target runs, in the normal
//! test suite: a crash the fuzzer found stays fixed.

use cliport::checkpoint::{read_safetensors_from, read_torch_zip_from};
use cliport::clip::{clean_prompt, ClipTokenizer, CONTEXT_LENGTH};
use cliport::data::parse_episode;
use cliport::eval::PromptFile;
use cliport::tasks::{VariantConfig, VariantTask};
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

/// What the fuzz target `target` does with `data` (see `fuzz/fuzz_targets/<target>.rs`).
fn run_target(target: &str, data: &[u8], tok: &ClipTokenizer) {
    match target {
        "tokenize" => {
            let text = String::from_utf8_lossy(data);
            let _ = clean_prompt(&text);
            if let Ok((ids, _)) = tok.encode_truncated(&text) {
                assert_eq!(ids.len(), CONTEXT_LENGTH);
            }
        }
        "safetensors" => {
            let mut cur = std::io::Cursor::new(data);
            let _ = read_safetensors_from(&mut cur, data.len() as u64, Path::new("f.safetensors"));
        }
        "torch_zip" => {
            let _ = read_torch_zip_from(std::io::Cursor::new(data), Path::new("f.ckpt"));
        }
        "episode_file" => {
            if let Ok(ep) = parse_episode(Path::new("f.safetensors"), data) {
                assert_eq!(ep.observations.len(), ep.actions.len() + 1);
            }
        }
        "prompts" => {
            if let Ok(f) = PromptFile::parse(Path::new("f.txt"), &String::from_utf8_lossy(data)) {
                let names: BTreeSet<String> = ["colors", "shape"].map(String::from).into();
                let _ = f.check("packing-shapes", &names, &BTreeSet::new(), "");
                let slots: BTreeMap<String, String> =
                    names.iter().map(|n| (n.clone(), "red".into())).collect();
                for t in &f.templates {
                    let _ = t.template.fill(&slots);
                }
            }
        }
        "task_toml" => {
            if let Ok(v) = VariantConfig::parse("f.toml", &String::from_utf8_lossy(data)) {
                let _ = v.max_steps.for_objects(8);
                let _ = VariantTask::new(v);
            }
        }
        other => panic!("no fuzz target {other}"),
    }
}

#[test]
fn committed_fuzz_inputs_give_values_or_errors() {
    let tok = ClipTokenizer::bundled().unwrap();
    let mut seen = 0;
    for root in ["fuzz/seeds", "fuzz/corpus", "fuzz/regressions"] {
        let Ok(targets) = std::fs::read_dir(root) else {
            continue;
        };
        for target in targets.flatten() {
            let name = target.file_name().to_string_lossy().to_string();
            for input in std::fs::read_dir(target.path()).unwrap().flatten() {
                let data = std::fs::read(input.path()).unwrap();
                let r = std::panic::catch_unwind(|| run_target(&name, &data, &tok));
                assert!(r.is_ok(), "{} panics", input.path().display());
                seen += 1;
            }
        }
    }
    assert!(seen > 20, "only {seen} committed inputs found");
}
