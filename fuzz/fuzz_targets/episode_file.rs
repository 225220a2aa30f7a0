//! Arbitrary bytes as an episode file: read it or refuse it, never panic.
#![no_main]

use cliport::data::parse_episode;
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    if let Ok(ep) = parse_episode(Path::new("fuzz.safetensors"), data) {
        assert_eq!(ep.observations.len(), ep.actions.len() + 1);
        assert_eq!(ep.instructions.len(), ep.actions.len());
    }
});
