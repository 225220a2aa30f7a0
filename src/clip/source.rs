//! Where a CLIP comes from: a local directory, a Hugging Face hub id (cached), or the CLIP copy
//! inside an original CLIPort checkpoint. Every failure is a [`ClipError`] that names the file or
//! id and says what to do.
//!
//! A CLIP directory (local or a hub snapshot) holds
//! - `config.json`: a [`ClipConfig`] (OpenAI `build_model` field names),
//! - `model.safetensors`: OpenAI state-dict names (`visual.…`, `transformer.resblocks.N.…`), any
//!   float dtype (upcast to f32); `num_batches_tracked` entries may be present or not,
//! - `tokenizer.json`: CLIP's BPE (`weights/clip-tokenizer/tokenizer.json` is one).

use super::config::ClipConfig;
use super::error::ClipError;
use super::model::Clip;
use super::tokenizer::ClipTokenizer;
use crate::checkpoint::{read_weights, StateDict};
use candle_core::{DType, Device};
use std::path::{Path, PathBuf};

/// The CLIP copy CLIPort's attention (pick) module owns, the default prefix inside a `.ckpt`.
pub const DEFAULT_CKPT_PREFIX: &str = "attention.attn_stream_two.clip_rn50";

/// The three files of a CLIP directory.
pub const CLIP_FILES: [&str; 3] = ["config.json", "model.safetensors", "tokenizer.json"];

/// Where to load a CLIP from.
#[derive(Clone, Debug, PartialEq)]
pub enum ClipSource {
    /// A directory with `config.json`, `model.safetensors`, `tokenizer.json`.
    Dir(PathBuf),
    /// A Hugging Face hub repository holding those three files. Files already in the cache
    /// (`cache_dir`, else `$HF_HOME/hub`, else `~/.cache/huggingface/hub`) are used as they are;
    /// missing ones are downloaded unless `offline` (default: `$HF_HUB_OFFLINE` is set).
    Hub {
        id: String,
        revision: String,
        cache_dir: Option<PathBuf>,
        offline: bool,
    },
    /// The CLIP weights under `prefix` inside an original CLIPort checkpoint (`.ckpt`/`.pth`
    /// torch zip, or a safetensors conversion of one); the bundled tokenizer is used.
    Checkpoint {
        path: PathBuf,
        prefix: String,
        config: ClipConfig,
    },
}

/// A loaded CLIP and the tokenizer that goes with it.
pub struct LoadedClip {
    pub clip: Clip,
    pub tokenizer: ClipTokenizer,
    pub config: ClipConfig,
    /// What it was loaded from, for messages.
    pub origin: String,
}

impl ClipSource {
    /// Read a command-line spec:
    /// - `hf:ORG/NAME[@REVISION]` (or `hub:`) → [`ClipSource::Hub`];
    /// - `PATH.ckpt`, `PATH.pth`, optionally `#PREFIX` (default [`DEFAULT_CKPT_PREFIX`]) →
    ///   [`ClipSource::Checkpoint`] with the RN50 config;
    /// - anything else → [`ClipSource::Dir`].
    pub fn parse(spec: &str) -> Self {
        let offline = std::env::var_os("HF_HUB_OFFLINE").is_some_and(|v| !v.is_empty() && v != "0");
        if let Some(rest) = spec
            .strip_prefix("hf:")
            .or_else(|| spec.strip_prefix("hub:"))
        {
            let (id, revision) = match rest.split_once('@') {
                Some((id, rev)) => (id.to_string(), rev.to_string()),
                None => (rest.to_string(), "main".to_string()),
            };
            return Self::Hub {
                id,
                revision,
                cache_dir: None,
                offline,
            };
        }
        let (path, prefix) = match spec.rsplit_once('#') {
            Some((p, pre)) => (p, Some(pre)),
            None => (spec, None),
        };
        let is_ckpt = [".ckpt", ".pth", ".pt"].iter().any(|e| path.ends_with(e));
        if is_ckpt || prefix.is_some() {
            return Self::Checkpoint {
                path: PathBuf::from(path),
                prefix: prefix.unwrap_or(DEFAULT_CKPT_PREFIX).to_string(),
                config: ClipConfig::rn50(),
            };
        }
        Self::Dir(PathBuf::from(spec))
    }

    /// Load the CLIP (f32 on `device`), checking every key and shape first.
    pub fn load(&self, device: &Device) -> Result<LoadedClip, ClipError> {
        match self {
            Self::Dir(dir) => load_dir(dir, device, &dir.display().to_string()),
            Self::Hub { id, .. } => {
                let [config, model, tokenizer] = self.hub_files()?;
                load_files(&config, &model, &tokenizer, device, &format!("hf:{id}"))
            }
            Self::Checkpoint {
                path,
                prefix,
                config,
            } => {
                let sd = read_weights(path)?.with_prefix(prefix)?;
                let clip = build(config, sd, device)?;
                Ok(LoadedClip {
                    clip,
                    tokenizer: ClipTokenizer::bundled()?,
                    config: config.clone(),
                    origin: format!("{}#{prefix}", path.display()),
                })
            }
        }
    }

    /// For [`ClipSource::Hub`]: local paths of `config.json`, `model.safetensors` and
    /// `tokenizer.json` (fetched into the cache if needed and allowed).
    pub fn hub_files(&self) -> Result<[PathBuf; 3], ClipError> {
        let Self::Hub {
            id,
            revision,
            cache_dir,
            offline,
        } = self
        else {
            return Err(ClipError::Hub {
                id: String::new(),
                why: "not a hub source".into(),
            });
        };
        hub::files(id, revision, cache_dir.as_deref(), *offline)
    }
}

/// Build a `Clip` from a state dict after checking keys and shapes against `cfg`.
pub fn build(cfg: &ClipConfig, sd: StateDict, device: &Device) -> Result<Clip, ClipError> {
    cfg.validate().map_err(|what| ClipError::Config {
        path: sd.origin().into(),
        what,
    })?;
    // `num_batches_tracked` is bookkeeping: accepted when present, not required.
    let expected: Vec<(String, Vec<usize>)> = cfg
        .state_dict_keys()
        .into_iter()
        .filter(|(k, _)| !k.ends_with("num_batches_tracked") || sd.get(k).is_some())
        .collect();
    sd.check(&expected)?;
    let vb = sd.upcast_f32()?.into_var_builder(DType::F32, device);
    Ok(Clip::new(cfg, vb)?)
}

/// Read and validate a `config.json`.
pub fn read_config(path: &Path) -> Result<ClipConfig, ClipError> {
    let text = std::fs::read_to_string(path).map_err(|e| ClipError::Io {
        path: path.to_path_buf(),
        source: e,
    })?;
    let value: serde_json::Value = serde_json::from_str(&text).map_err(|e| ClipError::Config {
        path: path.to_path_buf(),
        what: format!("not JSON: {e}"),
    })?;
    if value.get("vision_config").is_some() {
        return Err(ClipError::Config {
            path: path.to_path_buf(),
            what: "this is a Hugging Face ViT CLIP config (it has `vision_config`); load it with \
                   `cliport::clip::ClipVit` as a ViT backbone, not as the RN50 CLIP"
                .into(),
        });
    }
    let cfg: ClipConfig = serde_json::from_value(value).map_err(|e| ClipError::Config {
        path: path.to_path_buf(),
        what: format!(
            "{e}; expected the fields of ClipConfig, e.g. {}",
            serde_json::to_string(&ClipConfig::rn50()).unwrap_or_default()
        ),
    })?;
    cfg.validate().map_err(|what| ClipError::Config {
        path: path.to_path_buf(),
        what,
    })?;
    Ok(cfg)
}

fn load_dir(dir: &Path, device: &Device, origin: &str) -> Result<LoadedClip, ClipError> {
    if !dir.is_dir() {
        return Err(ClipError::MissingFile {
            dir: dir.to_path_buf(),
            missing: "the directory itself".into(),
        });
    }
    for f in CLIP_FILES {
        if !dir.join(f).is_file() {
            return Err(ClipError::MissingFile {
                dir: dir.to_path_buf(),
                missing: f.into(),
            });
        }
    }
    load_files(
        &dir.join("config.json"),
        &dir.join("model.safetensors"),
        &dir.join("tokenizer.json"),
        device,
        origin,
    )
}

fn load_files(
    config: &Path,
    model: &Path,
    tokenizer: &Path,
    device: &Device,
    origin: &str,
) -> Result<LoadedClip, ClipError> {
    let config = read_config(config)?;
    let tokenizer = ClipTokenizer::from_file(tokenizer)?;
    let sd = read_weights(model)?;
    let clip = build(&config, sd, device)?;
    Ok(LoadedClip {
        clip,
        tokenizer,
        config,
        origin: origin.to_string(),
    })
}

#[cfg(feature = "hub")]
mod hub {
    use super::{ClipError, CLIP_FILES};
    use hf_hub::{Cache, Repo, RepoType};
    use std::path::{Path, PathBuf};

    pub(super) fn files(
        id: &str,
        revision: &str,
        cache_dir: Option<&Path>,
        offline: bool,
    ) -> Result<[PathBuf; 3], ClipError> {
        let err = |why: String| ClipError::Hub {
            id: id.to_string(),
            why,
        };
        let cache = match cache_dir {
            Some(d) => Cache::new(d.to_path_buf()),
            None => Cache::from_env(),
        };
        let repo = Repo::with_revision(id.to_string(), RepoType::Model, revision.to_string());
        let cached = cache.repo(repo.clone());
        let mut paths = Vec::new();
        for f in CLIP_FILES {
            let p = match cached.get(f) {
                Some(p) => p,
                None if offline => {
                    return Err(err(format!(
                        "{f} (revision {revision}) is not in the cache {} and downloads are off \
                         (HF_HUB_OFFLINE)",
                        cache.path().display()
                    )))
                }
                None => {
                    let api = hf_hub::api::sync::ApiBuilder::from_cache(cache.clone())
                        .with_progress(true)
                        .build()
                        .map_err(|e| err(format!("cannot start the hub client: {e}")))?;
                    api.repo(repo.clone())
                        .get(f)
                        .map_err(|e| err(format!("downloading {f} failed: {e}")))?
                }
            };
            paths.push(p);
        }
        paths
            .try_into()
            .map_err(|_| err("expected three files".into()))
    }
}

#[cfg(not(feature = "hub"))]
mod hub {
    use super::ClipError;
    use std::path::{Path, PathBuf};

    pub(super) fn files(
        id: &str,
        _revision: &str,
        _cache_dir: Option<&Path>,
        _offline: bool,
    ) -> Result<[PathBuf; 3], ClipError> {
        Err(ClipError::Hub {
            id: id.to_string(),
            why: "this build has no hub client (cargo feature `hub` is off)".into(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parse_specs() {
        assert!(matches!(
            ClipSource::parse("hf:openai/clip-rn50@v2"),
            ClipSource::Hub { ref id, ref revision, .. } if id == "openai/clip-rn50" && revision == "v2"
        ));
        assert!(matches!(
            ClipSource::parse("runs/best.ckpt"),
            ClipSource::Checkpoint { ref prefix, .. } if prefix == DEFAULT_CKPT_PREFIX
        ));
        assert!(matches!(
            ClipSource::parse("runs/best.ckpt#transport.key_stream_two.clip_rn50"),
            ClipSource::Checkpoint { ref prefix, .. } if prefix == "transport.key_stream_two.clip_rn50"
        ));
        assert_eq!(
            ClipSource::parse("weights/rn50"),
            ClipSource::Dir("weights/rn50".into())
        );
    }
}
