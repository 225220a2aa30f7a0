//! Arbitrary bytes (as lossy UTF-8) and arbitrary strings through CLIP's text clean-up and
//! tokenizer: an error is fine, a panic or a non-77-id encoding is not.
#![no_main]

use cliport::clip::{clean_prompt, ClipTokenizer, CONTEXT_LENGTH};
use libfuzzer_sys::fuzz_target;
use std::sync::OnceLock;

fn tokenizer() -> &'static ClipTokenizer {
    static TOK: OnceLock<ClipTokenizer> = OnceLock::new();
    TOK.get_or_init(|| ClipTokenizer::bundled().expect("the bundled tokenizer loads"))
}

fuzz_target!(|data: &[u8]| {
    let text = String::from_utf8_lossy(data);
    let _ = clean_prompt(&text);
    let tok = tokenizer();
    if let Ok((ids, _cut)) = tok.encode_truncated(&text) {
        assert_eq!(ids.len(), CONTEXT_LENGTH);
    }
    if let Ok(ids) = tok.encode(&text) {
        assert_eq!(ids.len(), CONTEXT_LENGTH);
    }
});
