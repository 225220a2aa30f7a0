//! Instruction templates: text with named placeholders such as `{colors}` or `{bowl_color}` —
//! the tasks' own (filled from a goal, matched against a free instruction) and the prompt sets
//! of evaluation sweeps, parsed by this one parser.
//!
//! Syntax: a placeholder is `{name}` with `name` made of ASCII letters, digits and `_` (not
//! starting with a digit). Braces appear only as placeholders; any other `{` or `}` is an error.

use std::collections::BTreeMap;

/// One piece of a template: literal text or a placeholder name.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(crate) enum Piece {
    Text(String),
    Slot(String),
}

/// A parsed template.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Template {
    text: String,
    placeholders: Vec<String>,
}

/// What is wrong with a template (columns count characters from 1).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TemplateError {
    #[error("the template is empty")]
    Empty,
    #[error("column {col}: '{{' is never closed (placeholders look like {{colors}})")]
    Unclosed { col: usize },
    #[error("column {col}: '}}' without a matching '{{'")]
    Unopened { col: usize },
    #[error("column {col}: placeholder name {name:?} is not a name (letters, digits, _)")]
    BadName { name: String, col: usize },
    #[error("no value for placeholder {{{name}}} (the goal has: {known})")]
    MissingSlot { name: String, known: String },
}

fn is_name(s: &str) -> bool {
    let mut chars = s.chars();
    matches!(chars.next(), Some(c) if c.is_ascii_alphabetic() || c == '_')
        && chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
}

impl Template {
    /// Parses `text`; surrounding whitespace is kept as written.
    pub fn parse(text: &str) -> Result<Self, TemplateError> {
        if text.trim().is_empty() {
            return Err(TemplateError::Empty);
        }
        let mut placeholders = Vec::new();
        let mut open: Option<(usize, usize)> = None; // (column, byte offset after '{')
        for (col0, (byte, c)) in text.char_indices().enumerate() {
            let col = col0 + 1;
            match (c, open) {
                ('{', None) => open = Some((col, byte + 1)),
                ('{', Some((at, _))) => return Err(TemplateError::Unclosed { col: at }),
                ('}', None) => return Err(TemplateError::Unopened { col }),
                ('}', Some((at, start))) => {
                    let name = &text[start..byte];
                    if !is_name(name) {
                        return Err(TemplateError::BadName {
                            name: name.to_string(),
                            col: at,
                        });
                    }
                    if !placeholders.iter().any(|p| p == name) {
                        placeholders.push(name.to_string());
                    }
                    open = None;
                }
                _ => {}
            }
        }
        if let Some((col, _)) = open {
            return Err(TemplateError::Unclosed { col });
        }
        Ok(Self {
            text: text.to_string(),
            placeholders,
        })
    }

    /// The template as written.
    pub fn text(&self) -> &str {
        &self.text
    }

    /// Placeholder names in order of first appearance, each once.
    pub fn placeholders(&self) -> &[String] {
        &self.placeholders
    }

    /// The template as literal text and placeholders, in order.
    pub(crate) fn pieces(&self) -> Vec<Piece> {
        let mut out = Vec::new();
        let mut rest = self.text.as_str();
        // Parsing guaranteed well-formed braces with names inside.
        while let Some(open) = rest.find('{') {
            if open > 0 {
                out.push(Piece::Text(rest[..open].to_string()));
            }
            let after = &rest[open + 1..];
            let close = after.find('}').unwrap_or(after.len());
            out.push(Piece::Slot(after[..close].to_string()));
            rest = after.get(close + 1..).unwrap_or("");
        }
        if !rest.is_empty() {
            out.push(Piece::Text(rest.to_string()));
        }
        out
    }

    /// Replaces every `{name}` with `slots[name]`.
    pub fn fill(&self, slots: &BTreeMap<String, String>) -> Result<String, TemplateError> {
        let mut out = self.text.clone();
        for name in &self.placeholders {
            let value = slots.get(name).ok_or_else(|| TemplateError::MissingSlot {
                name: name.clone(),
                known: slots
                    .keys()
                    .map(|k| format!("{{{k}}}"))
                    .collect::<Vec<_>>()
                    .join(", "),
            })?;
            out = out.replace(&format!("{{{name}}}"), value);
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_placeholders_once_in_order() {
        let t =
            Template::parse("put the {pick_color} block in the {bowl_color} bowl, {pick_color}!")
                .unwrap();
        assert_eq!(t.placeholders(), ["pick_color", "bowl_color"]);
    }

    #[test]
    fn fills_every_occurrence() {
        let t = Template::parse("{a} and {b} and {a}").unwrap();
        let slots = BTreeMap::from([("a".into(), "red".into()), ("b".into(), "blue".into())]);
        assert_eq!(t.fill(&slots).unwrap(), "red and blue and red");
    }

    #[test]
    fn missing_slot_names_what_exists() {
        let t = Template::parse("pack the {shape}").unwrap();
        let err = t
            .fill(&BTreeMap::from([("colors".into(), "red".into())]))
            .unwrap_err();
        assert_eq!(
            err.to_string(),
            "no value for placeholder {shape} (the goal has: {colors})"
        );
    }

    #[test]
    fn rejects_bad_braces_with_columns() {
        assert_eq!(
            Template::parse("pack {colors").unwrap_err(),
            TemplateError::Unclosed { col: 6 }
        );
        assert_eq!(
            Template::parse("pack colors}").unwrap_err(),
            TemplateError::Unopened { col: 12 }
        );
        assert_eq!(
            Template::parse("a {b {c}").unwrap_err(),
            TemplateError::Unclosed { col: 3 }
        );
        assert_eq!(
            Template::parse("a {} b").unwrap_err(),
            TemplateError::BadName {
                name: String::new(),
                col: 3
            }
        );
        assert!(matches!(
            Template::parse("a {two words}"),
            Err(TemplateError::BadName { .. })
        ));
        assert!(matches!(
            Template::parse("{1x}"),
            Err(TemplateError::BadName { .. })
        ));
        assert_eq!(Template::parse("   ").unwrap_err(), TemplateError::Empty);
    }

    #[test]
    fn pieces_alternate_text_and_slots() {
        let t = Template::parse("put the {a} in {b}").unwrap();
        assert_eq!(
            t.pieces(),
            [
                Piece::Text("put the ".into()),
                Piece::Slot("a".into()),
                Piece::Text(" in ".into()),
                Piece::Slot("b".into()),
            ]
        );
        assert_eq!(
            Template::parse("{a}").unwrap().pieces(),
            [Piece::Slot("a".into())]
        );
    }

    #[test]
    fn text_without_placeholders_is_valid() {
        assert!(Template::parse("do it").unwrap().placeholders().is_empty());
    }
}
