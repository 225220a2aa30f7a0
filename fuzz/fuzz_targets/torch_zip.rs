//! Arbitrary bytes as a torch zip checkpoint (`.ckpt`): zip container, bounded pickle, storages
//! and views must give weights or an error, never a panic or an unbounded allocation.
#![no_main]

use cliport::checkpoint::read_torch_zip_from;
use libfuzzer_sys::fuzz_target;
use std::path::Path;

fuzz_target!(|data: &[u8]| {
    let _ = read_torch_zip_from(std::io::Cursor::new(data), Path::new("fuzz.ckpt"));
});
