//! Prompt sets: files of instruction templates, one per task family (`prompts/*.txt`).
//!
//! File format: UTF-8, one template per line; blank lines and lines starting with `#` are
//! skipped; surrounding whitespace is trimmed. The first template is the original phrasing.
//! A folder holds one file per family: `packing-boxes-pairs.txt` serves every task whose name
//! is `packing-boxes-pairs` or starts with `packing-boxes-pairs-` (the longest match wins).

use crate::tasks::{Template, TemplateError};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// One template and the line it came from (1-based).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PromptLine {
    pub line: usize,
    pub template: Template,
}

/// The templates of one prompt file, in file order.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct PromptFile {
    pub path: PathBuf,
    pub templates: Vec<PromptLine>,
}

/// A prompt file given on its own (it serves every task), or a folder of family files.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum PromptSet {
    File(PromptFile),
    Dir {
        dir: PathBuf,
        files: Vec<(String, PromptFile)>,
    },
}

/// What is wrong with a prompt set. Every variant names the file (and line) to fix.
#[derive(Debug, thiserror::Error)]
pub enum PromptError {
    #[error("cannot read prompts from {path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}:{line}: {source}")]
    Parse {
        path: PathBuf,
        line: usize,
        source: TemplateError,
    },
    #[error(
        "{path}: no templates (every line is blank or a # comment); write one template per line"
    )]
    Empty { path: PathBuf },
    #[error("{path}:{line}: the same template as line {first}; remove one")]
    Duplicate {
        path: PathBuf,
        line: usize,
        first: usize,
    },
    #[error("{dir}: no prompt files (*.txt) in this folder")]
    EmptyDir { dir: PathBuf },
    #[error("{dir}: no prompt file for task {task}; expected {task}.txt or a family file such as <family>.txt whose name starts the task name (found: {found})")]
    NoFileForTask {
        dir: PathBuf,
        task: String,
        found: String,
    },
    #[error("{path}:{line}: unknown placeholder {{{name}}} for task {task}; it can use {allowed}")]
    UnknownPlaceholder {
        path: PathBuf,
        line: usize,
        name: String,
        task: String,
        allowed: String,
    },
    #[error("{path}:{line}: the template lacks {{{name}}}, which task {task} needs to name its goal (the task's own template: {default:?})")]
    MissingPlaceholder {
        path: PathBuf,
        line: usize,
        name: String,
        task: String,
        default: String,
    },
}

fn braces(names: &BTreeSet<String>) -> String {
    names
        .iter()
        .map(|n| format!("{{{n}}}"))
        .collect::<Vec<_>>()
        .join(", ")
}

impl PromptFile {
    /// Reads and parses a prompt file; an empty file is an error.
    pub fn load(path: &Path) -> Result<Self, PromptError> {
        let text = std::fs::read_to_string(path).map_err(|source| PromptError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::parse(path, &text)
    }

    /// Parses prompt-file text (`path` is only used in errors).
    pub fn parse(path: &Path, text: &str) -> Result<Self, PromptError> {
        let mut templates: Vec<PromptLine> = Vec::new();
        for (i, raw) in text.lines().enumerate() {
            let line = i + 1;
            let trimmed = raw.trim();
            if trimmed.is_empty() || trimmed.starts_with('#') {
                continue;
            }
            let template = Template::parse(trimmed).map_err(|source| PromptError::Parse {
                path: path.to_path_buf(),
                line,
                source,
            })?;
            if let Some(first) = templates.iter().find(|t| t.template == template) {
                return Err(PromptError::Duplicate {
                    path: path.to_path_buf(),
                    line,
                    first: first.line,
                });
            }
            templates.push(PromptLine { line, template });
        }
        if templates.is_empty() {
            return Err(PromptError::Empty {
                path: path.to_path_buf(),
            });
        }
        Ok(Self {
            path: path.to_path_buf(),
            templates,
        })
    }

    /// Checks every template against a task: each placeholder must be one the task fills
    /// (`allowed`), and each of `required` (the placeholders of the task's own template) must
    /// appear, so that every phrasing still names the goal.
    pub fn check(
        &self,
        task: &str,
        allowed: &BTreeSet<String>,
        required: &BTreeSet<String>,
        default_template: &str,
    ) -> Result<(), PromptError> {
        for t in &self.templates {
            let used: BTreeSet<String> = t.template.placeholders().iter().cloned().collect();
            if let Some(name) = used.iter().find(|n| !allowed.contains(*n)) {
                return Err(PromptError::UnknownPlaceholder {
                    path: self.path.clone(),
                    line: t.line,
                    name: name.clone(),
                    task: task.to_string(),
                    allowed: braces(allowed),
                });
            }
            if let Some(name) = required.iter().find(|n| !used.contains(*n)) {
                return Err(PromptError::MissingPlaceholder {
                    path: self.path.clone(),
                    line: t.line,
                    name: name.clone(),
                    task: task.to_string(),
                    default: default_template.to_string(),
                });
            }
        }
        Ok(())
    }

    /// The template texts in file order.
    pub fn texts(&self) -> Vec<String> {
        self.templates
            .iter()
            .map(|t| t.template.text().to_string())
            .collect()
    }
}

impl PromptSet {
    /// Loads a prompt file or a folder of family files (`*.txt`).
    pub fn load(path: &Path) -> Result<Self, PromptError> {
        let meta = std::fs::metadata(path).map_err(|source| PromptError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        if !meta.is_dir() {
            return Ok(Self::File(PromptFile::load(path)?));
        }
        let entries = std::fs::read_dir(path).map_err(|source| PromptError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let mut paths = Vec::new();
        for entry in entries {
            let entry = entry.map_err(|source| PromptError::Io {
                path: path.to_path_buf(),
                source,
            })?;
            let p = entry.path();
            if p.extension().is_some_and(|e| e == "txt") && p.is_file() {
                paths.push(p);
            }
        }
        paths.sort();
        if paths.is_empty() {
            return Err(PromptError::EmptyDir {
                dir: path.to_path_buf(),
            });
        }
        let mut files = Vec::new();
        for p in paths {
            let family = p
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default();
            files.push((family, PromptFile::load(&p)?));
        }
        Ok(Self::Dir {
            dir: path.to_path_buf(),
            files,
        })
    }

    /// The prompt file that serves `task`.
    pub fn for_task(&self, task: &str) -> Result<&PromptFile, PromptError> {
        match self {
            Self::File(f) => Ok(f),
            Self::Dir { dir, files } => files
                .iter()
                .filter(|(family, _)| {
                    task == family
                        || (task.starts_with(family.as_str())
                            && task[family.len()..].starts_with('-'))
                })
                .max_by_key(|(family, _)| family.len())
                .map(|(_, f)| f)
                .ok_or_else(|| PromptError::NoFileForTask {
                    dir: dir.clone(),
                    task: task.to_string(),
                    found: files
                        .iter()
                        .map(|(f, _)| format!("{f}.txt"))
                        .collect::<Vec<_>>()
                        .join(", "),
                }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn set(names: &[&str]) -> BTreeSet<String> {
        names.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn skips_comments_and_blanks_and_keeps_lines() {
        let f = PromptFile::parse(
            Path::new("p.txt"),
            "# header\n\n  pack the {shape} \n#x\nput {shape} away\n",
        )
        .unwrap();
        assert_eq!(f.texts(), ["pack the {shape}", "put {shape} away"]);
        assert_eq!(f.templates[0].line, 3);
        assert_eq!(f.templates[1].line, 5);
    }

    #[test]
    fn empty_file_is_rejected() {
        let err = PromptFile::parse(Path::new("e.txt"), "# only a comment\n\n").unwrap_err();
        assert!(matches!(err, PromptError::Empty { .. }));
        assert!(err.to_string().starts_with("e.txt: no templates"));
    }

    #[test]
    fn parse_error_names_file_and_line() {
        let err = PromptFile::parse(Path::new("x.txt"), "ok {shape}\nbad {shape\n").unwrap_err();
        assert_eq!(
            err.to_string(),
            "x.txt:2: column 5: '{' is never closed (placeholders look like {colors})"
        );
    }

    #[test]
    fn duplicate_is_rejected() {
        let err = PromptFile::parse(Path::new("d.txt"), "a {x}\n b {x}\na {x}\n").unwrap_err();
        assert_eq!(
            err.to_string(),
            "d.txt:3: the same template as line 1; remove one"
        );
    }

    #[test]
    fn check_rejects_unknown_and_missing_placeholders() {
        let f = PromptFile::parse(
            Path::new("b.txt"),
            "put {pick_color} in {bowl_color}\nput {pick_colour} in {bowl_color}\n",
        )
        .unwrap();
        let allowed = set(&["pick_color", "bowl_color"]);
        let err = f
            .check("put-block-in-bowl-seen-colors", &allowed, &allowed, "t")
            .unwrap_err();
        assert_eq!(
            err.to_string(),
            "b.txt:2: unknown placeholder {pick_colour} for task put-block-in-bowl-seen-colors; it can use {bowl_color}, {pick_color}"
        );
        let f = PromptFile::parse(
            Path::new("b.txt"),
            "put {pick_color} in {bowl_color}\nput the block in a bowl\n",
        )
        .unwrap();
        let err = f
            .check(
                "put-block",
                &allowed,
                &allowed,
                "put the {pick_color} blocks in a {bowl_color} bowl",
            )
            .unwrap_err();
        assert!(
            matches!(err, PromptError::MissingPlaceholder { line: 2, ref name, .. } if name == "bowl_color")
        );
        assert!(
            f.check("put-block", &set(&["pick_color"]), &set(&[]), "t")
                .is_err(),
            "unknown checked without required"
        );
    }

    #[test]
    fn folder_resolves_family_by_longest_prefix() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::write(dir.path().join("packing.txt"), "pack {x}\n").unwrap();
        std::fs::write(dir.path().join("packing-shapes.txt"), "pack the {shape}\n").unwrap();
        std::fs::write(dir.path().join("README.md"), "not a prompt file\n").unwrap();
        let set = PromptSet::load(dir.path()).unwrap();
        assert_eq!(
            set.for_task("packing-shapes").unwrap().texts(),
            ["pack the {shape}"]
        );
        assert_eq!(
            set.for_task("packing-boxes-pairs-seen-colors")
                .unwrap()
                .texts(),
            ["pack {x}"]
        );
        assert!(set.for_task("packingx").is_err());
        let err = set
            .for_task("put-block-in-bowl-seen-colors")
            .unwrap_err()
            .to_string();
        assert!(
            err.ends_with("(found: packing-shapes.txt, packing.txt)"),
            "{err}"
        );
    }

    #[test]
    fn missing_path_and_empty_folder_are_errors() {
        let dir = tempfile::tempdir().unwrap();
        assert!(matches!(
            PromptSet::load(&dir.path().join("nope")),
            Err(PromptError::Io { .. })
        ));
        assert!(matches!(
            PromptSet::load(dir.path()),
            Err(PromptError::EmptyDir { .. })
        ));
    }
}
