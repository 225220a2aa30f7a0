//! Task variants as data: `tasks/*.toml`, compiled into the binary.

use super::{Split, TaskError};
use serde::Deserialize;
use std::sync::OnceLock;

/// The variant files (name, text). Add a variant by adding a file here and in `tasks/`.
const VARIANT_FILES: &[(&str, &str)] = &[
    (
        "packing-boxes-pairs-seen-colors.toml",
        include_str!("../../tasks/packing-boxes-pairs-seen-colors.toml"),
    ),
    (
        "packing-boxes-pairs-unseen-colors.toml",
        include_str!("../../tasks/packing-boxes-pairs-unseen-colors.toml"),
    ),
    (
        "packing-shapes.toml",
        include_str!("../../tasks/packing-shapes.toml"),
    ),
    (
        "assembling-kits-seq-seen-colors.toml",
        include_str!("../../tasks/assembling-kits-seq-seen-colors.toml"),
    ),
    (
        "assembling-kits-seq-unseen-colors.toml",
        include_str!("../../tasks/assembling-kits-seq-unseen-colors.toml"),
    ),
    (
        "separating-piles-seen-colors.toml",
        include_str!("../../tasks/separating-piles-seen-colors.toml"),
    ),
    (
        "separating-piles-unseen-colors.toml",
        include_str!("../../tasks/separating-piles-unseen-colors.toml"),
    ),
    (
        "stack-block-pyramid-seq-seen-colors.toml",
        include_str!("../../tasks/stack-block-pyramid-seq-seen-colors.toml"),
    ),
    (
        "stack-block-pyramid-seq-unseen-colors.toml",
        include_str!("../../tasks/stack-block-pyramid-seq-unseen-colors.toml"),
    ),
    (
        "towers-of-hanoi-seq-seen-colors.toml",
        include_str!("../../tasks/towers-of-hanoi-seq-seen-colors.toml"),
    ),
    (
        "towers-of-hanoi-seq-unseen-colors.toml",
        include_str!("../../tasks/towers-of-hanoi-seq-unseen-colors.toml"),
    ),
    (
        "align-rope.toml",
        include_str!("../../tasks/align-rope.toml"),
    ),
    (
        "put-block-in-bowl-seen-colors.toml",
        include_str!("../../tasks/put-block-in-bowl-seen-colors.toml"),
    ),
    (
        "put-block-in-bowl-unseen-colors.toml",
        include_str!("../../tasks/put-block-in-bowl-unseen-colors.toml"),
    ),
];

/// The family a variant belongs to (the code that builds its scenes).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Family {
    PutBlockInBowl,
    PackingBoxesPairs,
    PackingShapes,
    StackBlockPyramidSeq,
    TowersOfHanoiSeq,
    AssemblingKitsSeq,
    SeparatingPiles,
    AlignRope,
}

/// Step budget: `base + per_goal_object × goal objects`.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaxSteps {
    pub base: usize,
    #[serde(default)]
    pub per_goal_object: usize,
}

impl MaxSteps {
    /// Saturating: a task file with absurd numbers gives a huge budget, not an overflow.
    pub fn for_objects(&self, n: usize) -> usize {
        self.base
            .saturating_add(self.per_goal_object.saturating_mul(n))
    }
}

/// One list per split.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PerSplit<T> {
    pub train: T,
    pub val: T,
    pub test: T,
}

impl<T> PerSplit<T> {
    pub fn get(&self, split: Split) -> &T {
        match split {
            Split::Train => &self.train,
            Split::Val => &self.val,
            Split::Test => &self.test,
        }
    }
}

/// One task variant as written in its `tasks/*.toml` file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VariantConfig {
    pub name: String,
    pub family: Family,
    /// The instruction template; `{slot}` placeholders are filled from the goal.
    pub template: String,
    /// Other phrasings with the same slots, recognised by `cliport run`.
    #[serde(default)]
    pub aliases: Vec<String>,
    /// The instruction once every goal is done.
    pub completed: String,
    pub max_steps: MaxSteps,
    /// The motion primitive (`suction`, the default, or `push`).
    #[serde(default)]
    pub primitive: crate::sim::Primitive,
    /// Colour names (from `palette.toml`) per split.
    pub colors: PerSplit<Vec<String>>,
    /// Kitting shape indices per split (shape tasks only).
    #[serde(default)]
    pub shapes: Option<PerSplit<Vec<usize>>>,
    /// Family-specific scene parameters.
    pub scene: toml::Table,
    #[serde(skip)]
    pub file: String,
}

impl VariantConfig {
    /// Parses one variant file and checks its colour and shape names.
    pub fn parse(file: &str, text: &str) -> Result<Self, TaskError> {
        let err = |message: String| TaskError::Config {
            file: file.to_string(),
            message,
        };
        let mut v: VariantConfig = toml::from_str(text).map_err(|e| err(e.to_string()))?;
        v.file = file.to_string();
        let pal = super::palette();
        for split in [Split::Train, Split::Val, Split::Test] {
            let list = v.colors.get(split);
            if list.len() < 2 {
                return Err(err(format!("colors.{split} needs at least two colours")));
            }
            for c in list {
                if pal.rgb(c).is_none() {
                    return Err(err(format!(
                        "colors.{split} names `{c}`, which is not in palette.toml ({})",
                        pal.names().collect::<Vec<_>>().join(", ")
                    )));
                }
            }
            if let Some(shapes) = &v.shapes {
                for &s in shapes.get(split) {
                    if s >= pal.shapes.len() {
                        return Err(err(format!(
                            "shapes.{split} names shape {s}; there are {}",
                            pal.shapes.len()
                        )));
                    }
                }
            }
        }
        Ok(v)
    }

    /// The family's scene parameters, typed.
    pub fn scene_params<T: serde::de::DeserializeOwned>(&self) -> Result<T, TaskError> {
        toml::Value::Table(self.scene.clone())
            .try_into()
            .map_err(|e: toml::de::Error| TaskError::Config {
                file: self.file.clone(),
                message: format!("[scene]: {e}"),
            })
    }

    /// All templates (the default first) `cliport run` matches against.
    pub fn templates(&self) -> impl Iterator<Item = &str> {
        std::iter::once(self.template.as_str()).chain(self.aliases.iter().map(|s| s.as_str()))
    }
}

/// All variants, sorted by name. The files are part of the build, so a broken file is a bug:
/// tests parse every one; here a broken file is skipped with a message on stderr.
pub fn variants() -> &'static [VariantConfig] {
    static VARIANTS: OnceLock<Vec<VariantConfig>> = OnceLock::new();
    VARIANTS.get_or_init(|| {
        let mut out: Vec<VariantConfig> = VARIANT_FILES
            .iter()
            .filter_map(|(file, text)| match VariantConfig::parse(file, text) {
                Ok(v) => Some(v),
                Err(e) => {
                    eprintln!("warning: {e}");
                    None
                }
            })
            .collect();
        out.sort_by(|a, b| a.name.cmp(&b.name));
        out
    })
}

/// The variant called `name`.
pub fn variant(name: &str) -> Result<&'static VariantConfig, TaskError> {
    variants()
        .iter()
        .find(|v| v.name == name)
        .ok_or_else(|| TaskError::UnknownTask {
            name: name.to_string(),
            valid: variants().iter().map(|v| v.name.clone()).collect(),
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn absurd_step_budgets_saturate() {
        let m = MaxSteps {
            base: usize::MAX - 1,
            per_goal_object: usize::MAX / 2,
        };
        assert_eq!(m.for_objects(8), usize::MAX);
    }

    #[test]
    fn every_variant_file_parses() {
        for (file, text) in VARIANT_FILES {
            let v = VariantConfig::parse(file, text).unwrap();
            assert_eq!(format!("{}.toml", v.name), *file);
        }
        assert_eq!(variants().len(), VARIANT_FILES.len());
    }

    #[test]
    fn unseen_variants_differ_from_seen_only_at_evaluation() {
        for fam in [
            "packing-boxes-pairs",
            "put-block-in-bowl",
            "stack-block-pyramid-seq",
            "towers-of-hanoi-seq",
            "assembling-kits-seq",
        ] {
            let seen = variant(&format!("{fam}-seen-colors")).unwrap();
            let unseen = variant(&format!("{fam}-unseen-colors")).unwrap();
            assert_eq!(seen.colors.train, unseen.colors.train);
            assert_eq!(seen.colors.test, seen.colors.train);
            assert_ne!(unseen.colors.test, unseen.colors.train);
            assert!(unseen.colors.test.contains(&"orange".to_string()));
        }
    }

    #[test]
    fn unknown_task_lists_the_valid_names() {
        let e = variant("packing-boxes").unwrap_err().to_string();
        assert!(e.contains("packing-boxes-pairs-seen-colors"), "{e}");
        assert!(e.contains("put-block-in-bowl-unseen-colors"), "{e}");
    }

    #[test]
    fn bad_colour_is_reported_with_the_file() {
        let text = VARIANT_FILES[0].1.replace("\"cyan\"", "\"chartreuse\"");
        let e = VariantConfig::parse("x.toml", &text)
            .unwrap_err()
            .to_string();
        assert!(e.contains("x.toml") && e.contains("chartreuse"), "{e}");
    }
}
