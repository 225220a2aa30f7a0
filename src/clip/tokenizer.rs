//! CLIP's byte-level BPE tokenizer on the `tokenizers` crate.
//!
//! The BPE model, split regex, byte-to-unicode mapping and start/end tokens live in a
//! `tokenizer.json` built from OpenAI's merges file by [`build_tokenizer_json`] (the one shipped in
//! `weights/clip-tokenizer/` is compiled into the library: [`ClipTokenizer::bundled`]). The
//! clean-up CLIP applies before BPE (ftfy, HTML unescape, whitespace, lower-case) is done in
//! code ([`super::clean`]) because `tokenizers` has no such normaliser.

use super::clean::clean_prompt;
use super::error::ClipError;
use std::io::Read;
use std::path::Path;
use tokenizers::decoders::bpe::BPEDecoder;
use tokenizers::models::bpe::{Vocab, BPE};
use tokenizers::normalizers::replace::ReplacePattern;
use tokenizers::normalizers::{unicode::NFC, utils::Lowercase, Replace, Sequence};
use tokenizers::pre_tokenizers::byte_level::ByteLevel;
use tokenizers::pre_tokenizers::sequence::Sequence as PreSequence;
use tokenizers::pre_tokenizers::split::{Split, SplitPattern};
use tokenizers::processors::roberta::RobertaProcessing;
use tokenizers::{AddedToken, SplitDelimiterBehavior, Tokenizer};

/// Tokens per prompt, start and end included.
pub const CONTEXT_LENGTH: usize = 77;
/// `<|startoftext|>`.
pub const SOT_TOKEN: u32 = 49406;
/// `<|endoftext|>` (the largest id: the sentence feature is read at its position).
pub const EOT_TOKEN: u32 = 49407;
/// Vocabulary size.
pub const VOCAB_SIZE: usize = 49408;
/// Merges used from the merges file (lines 2..=48895).
pub const N_MERGES: usize = VOCAB_SIZE - 256 - 256 - 2;

/// CLIP's pre-tokenisation regex (applied to cleaned, lower-cased text).
pub const SPLIT_REGEX: &str =
    r"<\|startoftext\|>|<\|endoftext\|>|'s|'t|'re|'ve|'m|'ll|'d|[\p{L}]+|[\p{N}]|[^\s\p{L}\p{N}]+";

const BUNDLED_JSON: &str = include_str!("../../weights/clip-tokenizer/tokenizer.json");

/// CLIP's tokenizer: `encode` gives the 77 ids the original's `clip.tokenize` gives.
#[derive(Clone)]
pub struct ClipTokenizer {
    inner: Tokenizer,
}

impl std::fmt::Debug for ClipTokenizer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ClipTokenizer").finish_non_exhaustive()
    }
}

impl ClipTokenizer {
    /// The tokenizer shipped in `weights/clip-tokenizer/tokenizer.json` (compiled in).
    pub fn bundled() -> Result<Self, ClipError> {
        Self::from_json(
            BUNDLED_JSON,
            "the bundled weights/clip-tokenizer/tokenizer.json",
        )
    }

    /// A `tokenizer.json` on disk (for example one from a CLIP directory).
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self, ClipError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| ClipError::Io {
            path: path.to_path_buf(),
            source: e,
        })?;
        Self::from_json(&text, &path.display().to_string())
    }

    /// A tokenizer from the text of a `tokenizer.json`; `origin` names it in errors.
    pub fn from_json(json: &str, origin: &str) -> Result<Self, ClipError> {
        let inner: Tokenizer = json.parse().map_err(|e| ClipError::Tokenizer {
            what: format!(
                "{origin} is not a tokenizers JSON file ({e}); \
                 build one with `cliport tokenizer --merges bpe_simple_vocab_16e6.txt.gz --out DIR`"
            ),
        })?;
        let tok = Self { inner };
        // A file of the wrong vocabulary would give silently wrong ids: check the specials.
        for (s, id) in [("<|startoftext|>", SOT_TOKEN), ("<|endoftext|>", EOT_TOKEN)] {
            if tok.inner.token_to_id(s) != Some(id) {
                return Err(ClipError::Tokenizer {
                    what: format!(
                        "{origin} does not map {s} to {id}: it is not CLIP's BPE vocabulary"
                    ),
                });
            }
        }
        Ok(tok)
    }

    /// Start token, BPE ids, end token — not padded, not limited in length.
    pub fn encode_unpadded(&self, text: &str) -> Result<Vec<u32>, ClipError> {
        let cleaned = clean_prompt(text);
        let enc = self
            .inner
            .encode(cleaned.as_str(), true)
            .map_err(|e| ClipError::Tokenizer {
                what: format!("could not tokenize {text:?}: {e}"),
            })?;
        Ok(enc.get_ids().to_vec())
    }

    /// The 77 ids of `clip.tokenize(text)`: start, BPE ids, end, zero padding.
    ///
    /// A prompt of more than 77 tokens is an error ([`ClipError::TooLong`]), as in the reference,
    /// which raises instead of truncating. Callers that must accept any prompt (the CLI) use
    /// [`Self::encode_truncated`] and warn the user when it reports a cut.
    pub fn encode(&self, text: &str) -> Result<Vec<u32>, ClipError> {
        let ids = self.encode_unpadded(text)?;
        if ids.len() > CONTEXT_LENGTH {
            return Err(ClipError::TooLong {
                tokens: ids.len(),
                max: CONTEXT_LENGTH,
                prompt: text.chars().take(60).collect(),
            });
        }
        Ok(pad(ids))
    }

    /// Like [`Self::encode`] but a long prompt is cut to 77 tokens (the last one stays
    /// `<|endoftext|>`); the flag says whether anything was cut.
    pub fn encode_truncated(&self, text: &str) -> Result<(Vec<u32>, bool), ClipError> {
        let mut ids = self.encode_unpadded(text)?;
        let cut = ids.len() > CONTEXT_LENGTH;
        if cut {
            ids.truncate(CONTEXT_LENGTH);
            ids[CONTEXT_LENGTH - 1] = EOT_TOKEN;
        }
        Ok((pad(ids), cut))
    }

    /// Token strings (byte-to-unicode form, `</w>` word ends) of a prompt, for debugging.
    pub fn pieces(&self, text: &str) -> Result<Vec<String>, ClipError> {
        let ids = self.encode_unpadded(text)?;
        Ok(ids
            .iter()
            .map(|&i| self.inner.id_to_token(i).unwrap_or_default())
            .collect())
    }

    /// The underlying `tokenizers` object.
    pub fn inner(&self) -> &Tokenizer {
        &self.inner
    }
}

fn pad(mut ids: Vec<u32>) -> Vec<u32> {
    ids.resize(CONTEXT_LENGTH, 0);
    ids
}

/// GPT-2's byte → printable-character table, in CLIP's vocabulary order: bytes `!`..`~`,
/// `¡`..`¬`, `®`..`ÿ` as themselves, then the other 68 bytes as U+0100 + n.
pub fn bytes_to_unicode() -> Vec<(u8, char)> {
    let mut direct: Vec<u8> = (b'!'..=b'~').collect();
    direct.extend(0xA1u8..=0xAC);
    direct.extend(0xAEu8..=0xFF);
    let mut table: Vec<(u8, char)> = direct.iter().map(|&b| (b, b as char)).collect();
    let mut n = 0u32;
    for b in 0u8..=255 {
        if !direct.contains(&b) {
            table.push((b, char::from_u32(256 + n).unwrap_or('?')));
            n += 1;
        }
    }
    table
}

/// Read the merges from OpenAI's `bpe_simple_vocab_16e6.txt(.gz)`: the lines 2..=48895.
pub fn read_merges(path: &Path) -> Result<Vec<(String, String)>, ClipError> {
    let io = |e| ClipError::Io {
        path: path.to_path_buf(),
        source: e,
    };
    let raw = std::fs::read(path).map_err(io)?;
    let text = if raw.starts_with(&[0x1f, 0x8b]) {
        let mut s = String::new();
        flate2::read::GzDecoder::new(raw.as_slice())
            .read_to_string(&mut s)
            .map_err(io)?;
        s
    } else {
        String::from_utf8(raw).map_err(|_| ClipError::Tokenizer {
            what: format!("{} is not UTF-8 text", path.display()),
        })?
    };
    let merges: Vec<(String, String)> = text
        .split('\n')
        .skip(1)
        .take(N_MERGES)
        .filter_map(|l| {
            let mut it = l.split(' ');
            match (it.next(), it.next(), it.next()) {
                (Some(a), Some(b), None) => Some((a.to_string(), b.to_string())),
                _ => None,
            }
        })
        .collect();
    if merges.len() != N_MERGES {
        return Err(ClipError::Tokenizer {
            what: format!(
                "{} holds {} well-formed merges after its header, expected at least {N_MERGES} \
                 (is it CLIP's bpe_simple_vocab_16e6.txt.gz?)",
                path.display(),
                merges.len()
            ),
        });
    }
    Ok(merges)
}

/// Build CLIP's tokenizer from its merges and return it as `tokenizer.json` text (pretty).
pub fn build_tokenizer_json(merges: Vec<(String, String)>) -> Result<String, ClipError> {
    let err = |what: String| ClipError::Tokenizer { what };
    let bytes = bytes_to_unicode();
    let mut vocab = Vocab::new();
    let mut push = |s: String| {
        let id = vocab.len() as u32;
        vocab.insert(s, id);
    };
    for (_, c) in &bytes {
        push(c.to_string());
    }
    for (_, c) in &bytes {
        push(format!("{c}</w>"));
    }
    for (a, b) in &merges {
        push(format!("{a}{b}"));
    }
    push("<|startoftext|>".into());
    push("<|endoftext|>".into());
    if vocab.len() != VOCAB_SIZE {
        return Err(err(format!(
            "the merges give {} distinct vocabulary entries, expected {VOCAB_SIZE}",
            vocab.len()
        )));
    }
    let bpe = BPE::builder()
        .vocab_and_merges(vocab, merges)
        .end_of_word_suffix("</w>".into())
        .unk_token("<|endoftext|>".into())
        .build()
        .map_err(|e| err(format!("BPE build failed: {e}")))?;
    let mut tok = Tokenizer::new(bpe);
    let ws = Replace::new(ReplacePattern::Regex(r"\s+".into()), " ")
        .map_err(|e| err(format!("normaliser: {e}")))?;
    tok.with_normalizer(Some(Sequence::new(vec![
        NFC.into(),
        ws.into(),
        Lowercase.into(),
    ])))
    .map_err(|e| err(format!("normaliser: {e}")))?;
    let split = Split::new(
        SplitPattern::Regex(SPLIT_REGEX.into()),
        SplitDelimiterBehavior::Removed,
        true,
    )
    .map_err(|e| err(format!("split regex: {e}")))?;
    tok.with_pre_tokenizer(Some(PreSequence::new(vec![
        split.into(),
        ByteLevel::new(false, true, false).into(),
    ])));
    tok.with_post_processor(Some(
        RobertaProcessing::new(
            ("<|endoftext|>".into(), EOT_TOKEN),
            ("<|startoftext|>".into(), SOT_TOKEN),
        )
        .trim_offsets(false)
        .add_prefix_space(false),
    ));
    tok.with_decoder(Some(BPEDecoder::new("</w>".into())));
    tok.add_special_tokens([
        AddedToken::from("<|startoftext|>", true),
        AddedToken::from("<|endoftext|>", true),
    ])
    .map_err(|e| err(format!("special tokens: {e}")))?;
    tok.to_string(true)
        .map_err(|e| err(format!("serialising tokenizer.json: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn byte_table_order() {
        let t = bytes_to_unicode();
        assert_eq!(t.len(), 256);
        assert_eq!(t[0], (b'!', '!'));
        assert_eq!(t[188], (0u8, '\u{100}'));
        assert_eq!(t[255], (0xAD, char::from_u32(0x100 + 67).unwrap_or('?')));
    }

    #[test]
    fn known_ids_and_limits() -> Result<(), ClipError> {
        let tok = ClipTokenizer::bundled()?;
        let ids = tok.encode("a photo of a cat")?;
        assert_eq!(&ids[..7], &[49406, 320, 1125, 539, 320, 2368, 49407]);
        assert!(ids[7..].iter().all(|&i| i == 0));
        let long = "block ".repeat(80);
        assert!(matches!(
            tok.encode(&long),
            Err(ClipError::TooLong { tokens: 82, .. })
        ));
        let (cut, was_cut) = tok.encode_truncated(&long)?;
        assert!(was_cut);
        assert_eq!(cut.len(), CONTEXT_LENGTH);
        assert_eq!(cut[CONTEXT_LENGTH - 1], EOT_TOKEN);
        let (short, was_cut) = tok.encode_truncated("a photo of a cat")?;
        assert!(!was_cut);
        assert_eq!(short, ids);
        // A literal end token in the text is the special token.
        let ids = tok.encode("cat <|endoftext|>")?;
        assert_eq!(&ids[..4], &[49406, 2368, 49407, 49407]);
        Ok(())
    }
}
