//! Arbitrary text as a prompt file: parse it, check it against every task, fill its templates.
#![no_main]

use cliport::eval::PromptFile;
use libfuzzer_sys::fuzz_target;
use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    let Ok(file) = PromptFile::parse(Path::new("fuzz.txt"), &text) else {
        return;
    };
    let names: BTreeSet<String> = ["colors", "pick_color", "bowl_color", "shape"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    let _ = file.check(
        "packing-shapes",
        &names,
        &BTreeSet::new(),
        "pack the {shape} in the brown box",
    );
    let slots: BTreeMap<String, String> = names
        .iter()
        .map(|n| (n.clone(), "red".to_string()))
        .collect();
    for t in &file.templates {
        let _ = t.template.fill(&slots);
    }
    let _ = file.texts();
});
