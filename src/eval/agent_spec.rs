//! Which agent a sweep (or `cliport run`) uses, and the one function that builds it.

use super::error::EvalError;
use crate::agent::{Agent, CliportAgent};
use std::path::{Path, PathBuf};

pub use crate::bundle::{
    default_bundle, resolve_weights, BUNDLE_CONFIG, BUNDLE_TOKENIZER, BUNDLE_WEIGHTS,
    DEFAULT_BUNDLE, WEIGHTS_ENV,
};

/// The agent asked for on the command line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum AgentSpec {
    /// The scripted expert: reads the simulator state, needs no weights.
    Oracle,
    /// The learned CLIPort agent, from a weights folder (a bundle holding `model.safetensors`)
    /// or a checkpoint file (an original `.ckpt` or our `.safetensors`).
    Cliport {
        weights: Option<PathBuf>,
        checkpoint: Option<PathBuf>,
    },
}

impl AgentSpec {
    /// `"oracle"` or `"cliport"` (the `agent` field of reports).
    pub fn name(&self) -> &'static str {
        match self {
            Self::Oracle => "oracle",
            Self::Cliport { .. } => "cliport",
        }
    }

    /// Where the weights come from, as written in reports (`None` for the oracle).
    pub fn weights_label(&self) -> Option<String> {
        match self {
            Self::Oracle => None,
            Self::Cliport {
                weights: Some(w), ..
            } => Some(w.display().to_string()),
            Self::Cliport {
                checkpoint: Some(c),
                ..
            } => Some(c.display().to_string()),
            Self::Cliport { .. } => Some(match default_bundle() {
                Ok(Some(d)) => d.display().to_string(),
                _ => "none".to_string(),
            }),
        }
    }
}

/// The threads per tensor operation the learned agent of `spec` acts fastest with
/// ([`crate::model::ModelConfig::preferred_op_threads`]), when its weights state their config
/// ([`crate::model::stated_config`]: a config.json beside them or an export's metadata).
/// `None` for the expert, for weights that state no config (their preset is only known after
/// reading the tensors), and for weights that do not resolve (loading them reports that).
/// Candle sizes its thread pool once, so a program applies this before any tensor work.
pub fn preferred_op_threads(spec: &AgentSpec) -> Option<usize> {
    let AgentSpec::Cliport {
        weights,
        checkpoint,
    } = spec
    else {
        return None;
    };
    let path = resolve_weights(weights.as_deref(), checkpoint.as_deref()).ok()?;
    crate::model::stated_config(&path)
        .ok()
        .flatten()?
        .preferred_op_threads()
}

/// The learned agent from a weight file, with the configuration the file states
/// ([`crate::model::stated_config`]) or else the preset its keys match.
pub fn load_cliport_agent(path: &Path) -> Result<CliportAgent, EvalError> {
    CliportAgent::load(path, None).map_err(|source| EvalError::ModelLoad {
        path: path.to_path_buf(),
        source: Box::new(source),
    })
}

/// Builds the agent for `spec`; `None` stands for the scripted expert (the episode loop's
/// `Policy::Oracle`). This is the single place where the learned agent is constructed, for
/// `eval`, `run` and `bench` alike.
pub fn build_agent(spec: &AgentSpec) -> Result<Option<Box<dyn Agent>>, EvalError> {
    match spec {
        AgentSpec::Oracle => Ok(None),
        AgentSpec::Cliport {
            weights,
            checkpoint,
        } => {
            let path = resolve_weights(weights.as_deref(), checkpoint.as_deref())?;
            Ok(Some(Box::new(load_cliport_agent(&path)?)))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn oracle_needs_nothing_and_names_itself() {
        assert!(build_agent(&AgentSpec::Oracle).unwrap().is_none());
        assert_eq!(AgentSpec::Oracle.name(), "oracle");
        assert_eq!(AgentSpec::Oracle.weights_label(), None);
    }

    #[test]
    fn a_training_checkpoint_is_refused_with_the_export_command() {
        let dir = tempfile::tempdir().unwrap();
        let ckpt = dir.path().join("ckpt-0001000");
        std::fs::create_dir(&ckpt).unwrap();
        for f in [
            crate::bundle::CHECKPOINT_MODEL,
            crate::bundle::CHECKPOINT_OPTIMIZER,
            crate::bundle::CHECKPOINT_STATE,
        ] {
            std::fs::write(ckpt.join(f), b"x").unwrap();
        }
        let as_folder = resolve_weights(Some(&ckpt), None).unwrap_err().to_string();
        let as_file = resolve_weights(None, Some(&ckpt.join(crate::bundle::CHECKPOINT_MODEL)))
            .unwrap_err()
            .to_string();
        for msg in [as_folder, as_file] {
            assert!(msg.contains("training checkpoint"), "{msg}");
            assert!(
                msg.contains(&format!("cliport export --checkpoint {}", ckpt.display())),
                "{msg}"
            );
        }
        // Without the state and optimiser files the folder is ordinary weights.
        std::fs::remove_file(ckpt.join(crate::bundle::CHECKPOINT_STATE)).unwrap();
        assert_eq!(
            resolve_weights(Some(&ckpt), None).unwrap(),
            ckpt.join(BUNDLE_WEIGHTS)
        );
    }

    #[test]
    fn the_shipped_bundle_prefers_one_thread_per_operation() {
        let bundle = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
            .join("weights")
            .join(DEFAULT_BUNDLE);
        let folder = AgentSpec::Cliport {
            weights: Some(bundle.clone()),
            checkpoint: None,
        };
        assert_eq!(preferred_op_threads(&folder), Some(1));
        let file = AgentSpec::Cliport {
            weights: None,
            checkpoint: Some(bundle.join(BUNDLE_WEIGHTS)),
        };
        assert_eq!(preferred_op_threads(&file), Some(1));
        assert_eq!(preferred_op_threads(&AgentSpec::Oracle), None);
        let missing = AgentSpec::Cliport {
            weights: Some(bundle.join("no-such-folder")),
            checkpoint: None,
        };
        assert_eq!(preferred_op_threads(&missing), None);
    }

    #[test]
    fn labels_say_where_weights_come_from() {
        let s = AgentSpec::Cliport {
            weights: None,
            checkpoint: Some("m.ckpt".into()),
        };
        assert_eq!(s.name(), "cliport");
        assert_eq!(s.weights_label().as_deref(), Some("m.ckpt"));
    }

    #[test]
    fn weights_resolve_in_folders_and_fail_clearly() {
        let dir = tempfile::tempdir().unwrap();
        let d = dir.path();
        match default_bundle().unwrap() {
            Some(bundle) => assert_eq!(
                resolve_weights(None, None).unwrap(),
                bundle.join(BUNDLE_WEIGHTS)
            ),
            None => assert!(matches!(
                resolve_weights(None, None),
                Err(crate::bundle::BundleError::NoWeights)
            )),
        }
        let err = resolve_weights(Some(d), None).unwrap_err().to_string();
        assert!(err.contains("holds no model.safetensors"), "{err}");
        std::fs::write(d.join("a.ckpt"), b"x").unwrap();
        assert_eq!(resolve_weights(Some(d), None).unwrap(), d.join("a.ckpt"));
        std::fs::write(d.join("b.safetensors"), b"x").unwrap();
        let err = resolve_weights(Some(d), None).unwrap_err().to_string();
        assert!(
            err.contains("several weight files (a.ckpt, b.safetensors)"),
            "{err}"
        );
        std::fs::write(d.join(BUNDLE_WEIGHTS), b"x").unwrap();
        assert_eq!(
            resolve_weights(Some(d), None).unwrap(),
            d.join(BUNDLE_WEIGHTS)
        );
        assert_eq!(
            resolve_weights(None, Some(&d.join("a.ckpt"))).unwrap(),
            d.join("a.ckpt")
        );
        assert!(resolve_weights(None, Some(&d.join("nope.ckpt"))).is_err());
        assert!(resolve_weights(Some(&d.join("nope")), None).is_err());
    }

    #[test]
    fn unreadable_weights_are_a_load_error_naming_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let f = dir.path().join("broken.safetensors");
        std::fs::write(&f, b"not a safetensors file").unwrap();
        let spec = AgentSpec::Cliport {
            weights: None,
            checkpoint: Some(f.clone()),
        };
        let err = build_agent(&spec).err().unwrap();
        assert!(matches!(err, EvalError::ModelLoad { .. }), "{err}");
        assert!(err.to_string().contains("broken.safetensors"), "{err}");
    }
}
