//! CLIP's prompt clean-up before BPE: `basic_clean` (ftfy, HTML unescape twice, strip),
//! `whitespace_clean` and Python's `str.lower`, written out in Rust.
//!
//! `ftfy.fix_text` (default settings) is approximated by the fixes that matter for instructions,
//! in ftfy's order: HTML unescape when the text has no `<`, UTF-8 read as Windows-1252/Latin-1
//! ("mojibake", `cafÃ©` → `café`), stray C1 controls, Latin ligatures, full/half-width forms
//! (NFKC of U+3000 and U+FF01..U+FFEF), curly quotes, `\r\n` line breaks, removal of control
//! and format characters ftfy drops, and NFC normalisation. Not done: terminal escapes,
//! surrogate repair, lossy-sequence replacement. ftfy's statistical
//! "badness" heuristic is not reproduced: every well-formed UTF-8 sequence spelled in
//! Windows-1252 characters is decoded (text that really means `Ã©` is rare in instructions).
//! HTML references: numeric ones as Python decodes them, named ones from the HTML 4 set
//! (`html_entities.rs`), including the legacy forms without `;`.

use super::html_entities::ENTITIES;
use tokenizers::normalizers::unicode::{NFC, NFKC};
use tokenizers::{NormalizedString, Normalizer};

/// The full clean-up CLIP applies: `whitespace_clean(basic_clean(text)).lower()`.
pub fn clean_prompt(text: &str) -> String {
    let fixed = fix_text(text);
    let once = html_unescape(&fixed);
    let twice = html_unescape(&once);
    whitespace_clean(twice.trim_matches(is_py_space)).to_lowercase()
}

/// Python's `str.isspace` / regex `\s` for `str` patterns (Unicode White_Space plus the
/// information separators U+001C..U+001F).
fn is_py_space(c: char) -> bool {
    c.is_whitespace() || ('\u{1c}'..='\u{1f}').contains(&c)
}

/// Every run of whitespace becomes one space; leading and trailing whitespace goes.
pub fn whitespace_clean(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut pending_space = false;
    for c in text.chars() {
        if is_py_space(c) {
            pending_space = !out.is_empty();
        } else {
            if pending_space {
                out.push(' ');
                pending_space = false;
            }
            out.push(c);
        }
    }
    out
}

/// The subset of `ftfy.fix_text` described in the module docs.
pub fn fix_text(text: &str) -> String {
    let t = if text.contains('<') {
        text.to_string()
    } else {
        unescape(text, false)
    };
    let t = fix_mojibake(&t);
    let mut out = String::with_capacity(t.len());
    for c in t.chars().map(fix_c1) {
        if is_ftfy_control(c) {
            continue;
        }
        if is_ligature(c) || c == '\u{3000}' || ('\u{FF01}'..='\u{FFEF}').contains(&c) {
            out.push_str(&normalize(&c.to_string(), &NFKC));
        } else {
            out.push(match c {
                '‘' | '’' | '‚' | '‛' => '\'',
                '“' | '”' | '„' | '‟' => '"',
                _ => c,
            });
        }
    }
    let out = out.replace("\r\n", "\n");
    normalize(&out, &NFC)
}

fn normalize(text: &str, form: &dyn Normalizer) -> String {
    let mut n = NormalizedString::from(text);
    match form.normalize(&mut n) {
        Ok(()) => n.get().to_string(),
        Err(_) => text.to_string(),
    }
}

/// ftfy's `remove_control_chars` set (tab, line feed, form feed, carriage return are kept).
fn is_ftfy_control(c: char) -> bool {
    matches!(c,
        '\u{0}'..='\u{8}' | '\u{b}' | '\u{e}'..='\u{1f}' | '\u{7f}'
        | '\u{206a}'..='\u{206f}' | '\u{feff}' | '\u{fff9}'..='\u{fffc}'
        | '\u{1d173}'..='\u{1d17a}' | '\u{e0000}'..='\u{e007f}')
}

/// ftfy's `fix_latin_ligatures` characters (replaced by their NFKC letters).
fn is_ligature(c: char) -> bool {
    matches!(c, 'Ĳ' | 'ĳ' | 'ŉ' | 'Ǳ'..='ǳ' | 'Ǆ'..='ǌ' | 'ﬀ'..='ﬆ')
}

/// Windows-1252 bytes 0x80..0x9F (None = undefined; ftfy's "sloppy" codec maps those to the
/// C1 control with the same number).
const CP1252_HIGH: [Option<char>; 32] = [
    Some('€'),
    None,
    Some('‚'),
    Some('ƒ'),
    Some('„'),
    Some('…'),
    Some('†'),
    Some('‡'),
    Some('ˆ'),
    Some('‰'),
    Some('Š'),
    Some('‹'),
    Some('Œ'),
    None,
    Some('Ž'),
    None,
    None,
    Some('‘'),
    Some('’'),
    Some('“'),
    Some('”'),
    Some('•'),
    Some('–'),
    Some('—'),
    Some('˜'),
    Some('™'),
    Some('š'),
    Some('›'),
    Some('œ'),
    None,
    Some('ž'),
    Some('Ÿ'),
];

/// The byte a character has in "sloppy" Windows-1252, if any.
fn sloppy_cp1252_byte(c: char) -> Option<u8> {
    let u = c as u32;
    if u < 0x80 || (0xA0..=0xFF).contains(&u) {
        return Some(u as u8);
    }
    if (0x80..=0x9F).contains(&u) {
        return Some(u as u8);
    }
    CP1252_HIGH
        .iter()
        .position(|&m| m == Some(c))
        .map(|i| 0x80 + i as u8)
}

/// Replace every run of characters that spells a well-formed multi-byte UTF-8 sequence in
/// Windows-1252 by the character it encodes.
fn fix_mojibake(text: &str) -> String {
    let chars: Vec<char> = text.chars().collect();
    let bytes: Vec<Option<u8>> = chars.iter().map(|&c| sloppy_cp1252_byte(c)).collect();
    let mut out = String::with_capacity(text.len());
    let mut i = 0;
    while i < chars.len() {
        if let Some(len) = bytes[i].and_then(utf8_len) {
            if i + len <= chars.len() {
                let seq: Option<Vec<u8>> = bytes[i..i + len].iter().copied().collect();
                if let Some(seq) = seq {
                    let continuation = seq[1..].iter().all(|b| (0x80..=0xBF).contains(b));
                    if continuation {
                        if let Ok(s) = std::str::from_utf8(&seq) {
                            out.push_str(s);
                            i += len;
                            continue;
                        }
                    }
                }
            }
        }
        out.push(chars[i]);
        i += 1;
    }
    out
}

/// Length of the UTF-8 sequence a lead byte starts (multi-byte leads only).
fn utf8_len(lead: u8) -> Option<usize> {
    match lead {
        0xC2..=0xDF => Some(2),
        0xE0..=0xEF => Some(3),
        0xF0..=0xF4 => Some(4),
        _ => None,
    }
}

/// C1 control characters left over are read as the Windows-1252 character of that byte.
fn fix_c1(c: char) -> char {
    let u = c as u32;
    if (0x80..=0x9F).contains(&u) {
        CP1252_HIGH[(u - 0x80) as usize].unwrap_or(c)
    } else {
        c
    }
}

/// Python's `html.unescape`: numeric references (with Windows-1252 fix-ups of 0x80..0x9F,
/// U+FFFD for invalid code points) and the named references of [`ENTITIES`].
pub fn html_unescape(text: &str) -> String {
    unescape(text, true)
}

/// `legacy`: also the forms without `;` (Python's `html.unescape`); ftfy's own unescape step
/// only replaces complete `&name;` / `&#N;` references.
fn unescape(text: &str, legacy: bool) -> String {
    if !text.contains('&') {
        return text.to_string();
    }
    let mut out = String::with_capacity(text.len());
    let mut rest = text;
    while let Some(pos) = rest.find('&') {
        out.push_str(&rest[..pos]);
        let after = &rest[pos + 1..];
        match decode_reference(after, legacy) {
            Some((decoded, used)) => {
                out.push_str(&decoded);
                rest = &after[used..];
            }
            None => {
                out.push('&');
                rest = after;
            }
        }
    }
    out.push_str(rest);
    out
}

/// Decode the reference after an `&`; returns the replacement and how many bytes it used.
fn decode_reference(s: &str, legacy: bool) -> Option<(String, usize)> {
    if let Some(num) = s.strip_prefix('#') {
        let (digits, radix, skip) = match num.strip_prefix(['x', 'X']) {
            Some(hex) => (hex, 16, 2),
            None => (num, 10, 1),
        };
        let n_digits = digits.chars().take_while(|c| c.is_digit(radix)).count();
        if n_digits == 0 {
            return None;
        }
        let value = u64::from_str_radix(&digits[..n_digits], radix).unwrap_or(u64::MAX);
        let semi = digits[n_digits..].starts_with(';');
        if !semi && !legacy {
            return None;
        }
        return Some((numeric_char(value), skip + n_digits + semi as usize));
    }
    // Named: the longest name accepted, as Python tries `name;` first, then legacy prefixes.
    // Names are ASCII and at most 32 bytes: the cut backs off to a character boundary (a
    // cut inside a multi-byte character panicked; found by tests/parsers_prop.rs).
    let mut name_len = s
        .char_indices()
        .find(|&(_, c)| matches!(c, '\t' | '\n' | '\x0c' | ' ' | '<' | '&' | '#' | ';'))
        .map(|(i, _)| i)
        .unwrap_or(s.len())
        .min(32);
    while !s.is_char_boundary(name_len) {
        name_len -= 1;
    }
    let name = &s[..name_len];
    if s[name_len..].starts_with(';') {
        if let Ok(i) = ENTITIES.binary_search_by(|e| e.0.cmp(name)) {
            return Some((ENTITIES[i].1.to_string(), name_len + 1));
        }
    }
    if !legacy {
        return None;
    }
    for len in (1..=name_len.min(32)).rev() {
        if !name.is_char_boundary(len) {
            continue;
        }
        if let Ok(i) = ENTITIES.binary_search_by(|e| e.0.cmp(&name[..len])) {
            if ENTITIES[i].2 {
                return Some((ENTITIES[i].1.to_string(), len));
            }
        }
    }
    None
}

/// Python's rules for `&#N;`.
fn numeric_char(value: u64) -> String {
    if (0x80..=0x9F).contains(&value) {
        if let Some(c) = CP1252_HIGH[(value - 0x80) as usize] {
            return c.to_string();
        }
        // Python keeps the undefined ones as the C1 control itself.
        return char::from_u32(value as u32)
            .map(String::from)
            .unwrap_or_default();
    }
    if value == 0 || (0xD800..=0xDFFF).contains(&value) || value > 0x10FFFF {
        return '\u{FFFD}'.to_string();
    }
    let v = value as u32;
    // Python drops control characters and non-characters from numeric references.
    let invalid = (0x1..=0x8).contains(&v)
        || v == 0xB
        || (0xE..=0x1F).contains(&v)
        || (0x7F..=0x9F).contains(&v)
        || (0xFDD0..=0xFDEF).contains(&v)
        || (v & 0xFFFF) >= 0xFFFE;
    if invalid {
        return String::new();
    }
    char::from_u32(v).map(String::from).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_long_reference_name_is_cut_on_a_character_boundary() {
        // 31 ASCII bytes then a 2-byte character across byte 32 (the proptest's minimal case).
        let text = format!("&{}Σ", "a".repeat(31));
        assert_eq!(html_unescape(&text), text);
        let found = "&0ⶠA𑊊ቘꢀᲐ꒐¡0𑼾฿Σ";
        assert_eq!(html_unescape(found), found);
        let _ = clean_prompt(found);
    }

    #[test]
    fn html_references() {
        assert_eq!(
            html_unescape("a &amp; b &#39;c&#x27; &lt;x&gt; &amp"),
            "a & b 'c' <x> &"
        );
        // Expected values are Python 3's `html.unescape` outputs.
        assert_eq!(html_unescape("&notaname; &#; &"), "¬aname; &#; &");
        assert_eq!(
            html_unescape("&zzz; &ampx &#0; &#x110000; &#1;x"),
            "&zzz; &x \u{fffd} \u{fffd} x"
        );
        assert_eq!(html_unescape("&#150;"), "–");
        // Python: "&notit;" → "¬it;" (legacy prefix `not`).
        assert_eq!(html_unescape("&notit;"), "¬it;");
        // Twice, as CLIP does: "&amp;lt;" → "&lt;" → "<".
        assert_eq!(clean_prompt("&amp;lt;"), "<");
    }

    #[test]
    fn whitespace_and_case() {
        assert_eq!(clean_prompt("  Put \t the\nRED  one "), "put the red one");
        assert_eq!(clean_prompt(""), "");
    }

    #[test]
    fn mojibake_and_friends() {
        assert_eq!(fix_text("cafÃ©"), "café");
        // Not mojibake: a lone Latin-1 letter stays.
        assert_eq!(fix_text("café-crème naïve"), "café-crème naïve");
        assert_eq!(fix_text("it’s ﬁne"), "it's fine");
        assert_eq!(fix_text("ＡＢ１"), "AB1");
        // "â€™" is the mojibake of the right single quote, which then gets straightened.
        assert_eq!(fix_text("donâ€™t"), "don't");
        // Half-width katakana (NFKC, then NFC joins the voiced mark), controls dropped.
        assert_eq!(fix_text("ｶﾞ a\u{b}b\u{feff}"), "ガ ab");
        assert_eq!(fix_text("Ǆ"), "DŽ");
        // ftfy unescapes once more when the text has no '<'.
        assert_eq!(clean_prompt("&amp;amp;lt;"), "<");
        assert_eq!(clean_prompt("<&amp;amp;lt;"), "<&lt;");
        // ... but only complete references: "&ampamp;" → (ftfy) same → "&amp;" → "&".
        assert_eq!(clean_prompt("&ampamp;"), "&");
    }
}
