//! Arbitrary text as a task variant file: parse and check it, then build its task and scene
//! parameters; an error is fine, a panic is not.
#![no_main]

use cliport::tasks::{VariantConfig, VariantTask};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    let Ok(v) = VariantConfig::parse("fuzz.toml", &text) else {
        return;
    };
    let _ = v.templates().count();
    let _ = v.max_steps.for_objects(8);
    let _ = VariantTask::new(v);
});
