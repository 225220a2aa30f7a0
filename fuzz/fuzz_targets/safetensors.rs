//! Arbitrary bytes as a safetensors file: the streaming reader (header rules, then every
//! tensor) must return weights or an error, never panic or allocate beyond the input.
#![no_main]

use cliport::checkpoint::read_safetensors_from;
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let mut cur = std::io::Cursor::new(data);
    if let Ok(sd) =
        read_safetensors_from(&mut cur, data.len() as u64, Path::new("fuzz.safetensors"))
    {
        // What was read fits in what was given.
        let bytes: usize = sd
            .iter()
            .map(|(_, t)| t.elem_count() * t.dtype().size_in_bytes())
            .sum();
        assert!(bytes <= data.len());
    }
});
