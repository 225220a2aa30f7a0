//! Loading CLIPort weights: an original Lightning checkpoint (`.ckpt`, torch zip) or our own
//! safetensors file, checked key by key against a configuration (every problem reported at
//! once), with the three CLIP copies' identical tensors shared in memory.

use super::config::ModelConfig;
use super::keys::state_dict_keys;
use super::two_stream::Cliport;
use crate::checkpoint::{read_raw, CheckpointError, StateDict};
use candle_core::{DType, Device, Tensor};
use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

/// Why weights could not become a model.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    #[error("{path}: the tensors fit no preset ({presets}); closest is `{closest}`:\n{detail}")]
    NoPreset {
        path: PathBuf,
        presets: String,
        closest: String,
        detail: String,
    },
    #[error("{path}: not a CLIPort model config: {detail}")]
    Config { path: PathBuf, detail: String },
    #[error("the CLIP tokenizer: {0}")]
    Tokenizer(#[source] crate::clip::ClipError),
    #[error("building the model from {path}: {source}")]
    Build {
        path: PathBuf,
        source: candle_core::Error,
    },
}

/// What loading found and did.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize)]
pub struct LoadReport {
    pub tensors: usize,
    /// Tensors of the key/query CLIP copies equal to the attention copy's, shared in memory.
    pub shared_tensors: usize,
    pub shared_bytes: u64,
    /// Whether the key / query text towers equal the attention's (one text encoding serves all).
    pub shared_text: [bool; 2],
    /// Stored dtype → tensor count.
    pub dtypes: BTreeMap<String, usize>,
}

pub use crate::bundle::{BUNDLE_CONFIG, BUNDLE_WEIGHTS};
/// The safetensors metadata key under which an export also states its `ModelConfig` (JSON), so
/// that the file alone, copied away from its `config.json`, still loads as its network.
pub const CONFIG_METADATA: &str = "cliport.model_config";

/// The model configuration a weight file states: [`BUNDLE_CONFIG`] beside a
/// [`BUNDLE_WEIGHTS`] (what `cliport export` writes, with the rotation count and input grid a
/// key list cannot show), else the config an export stores in the safetensors metadata under
/// [`CONFIG_METADATA`] (so the file alone, renamed or copied elsewhere, is still its network).
/// `None` for files that state none: their preset is detected from the keys. A config that is
/// there but broken is an error, never a silent fallback.
pub fn stated_config(weights_file: &Path) -> Result<Option<ModelConfig>, LoadError> {
    let parse = |text: &str, source: &Path| {
        serde_json::from_str(text)
            .map(Some)
            .map_err(|e| LoadError::Config {
                path: source.to_path_buf(),
                detail: e.to_string(),
            })
    };
    if weights_file
        .file_name()
        .is_some_and(|n| n == BUNDLE_WEIGHTS)
    {
        let path = weights_file.with_file_name(BUNDLE_CONFIG);
        if path.is_file() {
            let text = std::fs::read_to_string(&path).map_err(|source| CheckpointError::Io {
                path: path.clone(),
                source,
            })?;
            return parse(&text, &path);
        }
    }
    if weights_file.extension().is_none_or(|x| x != "safetensors") {
        return Ok(None);
    }
    // An unreadable header is the weight reader's to report, with its own message.
    match crate::checkpoint::read_safetensors_metadata(weights_file) {
        Ok(meta) => match meta.get(CONFIG_METADATA) {
            Some(text) => parse(text, weights_file),
            None => Ok(None),
        },
        Err(_) => Ok(None),
    }
}

const CLIP_PREFIXES: [&str; 3] = [
    "attention.attn_stream_two.clip_rn50.",
    "transport.key_stream_two.clip_rn50.",
    "transport.query_stream_two.clip_rn50.",
];

/// The state dict without its `num_batches_tracked` counters (never read; a file may or may
/// not hold them), to check against [`expected_keys`].
pub fn without_counters(sd: &StateDict) -> StateDict {
    StateDict::new(
        sd.iter()
            .filter(|(k, _)| !k.ends_with("num_batches_tracked"))
            .map(|(k, t)| (k.to_string(), t.clone()))
            .collect(),
        sd.origin(),
    )
}

/// The expected (key, shape) list without the integer `num_batches_tracked` counters (which a
/// file may or may not hold; they are never read).
pub fn expected_keys(cfg: &ModelConfig) -> Vec<(String, Vec<usize>)> {
    state_dict_keys(cfg)
        .into_iter()
        .filter(|(k, _)| !k.ends_with("num_batches_tracked"))
        .collect()
}

fn same(a: &Tensor, b: &Tensor) -> candle_core::Result<bool> {
    if a.dims() != b.dims() || a.dtype() != b.dtype() {
        return Ok(false);
    }
    let ne = a
        .ne(b)?
        .to_dtype(DType::F32)?
        .sum_all()?
        .to_scalar::<f32>()?;
    Ok(ne == 0.0)
}

/// Drops the `num_batches_tracked` counters, checks keys and shapes against `cfg` (one error
/// listing every problem), shares the CLIP tensors that are equal across the three copies and
/// upcasts floating tensors to f32 (each shared tensor once).
pub fn prepare(
    sd: StateDict,
    cfg: &ModelConfig,
) -> Result<(StateDict, LoadReport), CheckpointError> {
    let origin = sd.origin().to_string();
    let mut report = LoadReport::default();
    for (_, t) in sd.iter() {
        *report
            .dtypes
            .entry(format!("{:?}", t.dtype()).to_lowercase())
            .or_default() += 1;
    }
    let sd = without_counters(&sd);
    sd.check(&expected_keys(cfg))?;
    report.tensors = sd.len();

    // Share: a key/query CLIP tensor equal to the attention copy's becomes that tensor.
    let mut text_equal = [true, true];
    let mut entries: Vec<(String, Tensor)> = Vec::with_capacity(sd.len());
    for (k, t) in sd.iter() {
        let mut t = t.clone();
        for (copy, prefix) in CLIP_PREFIXES.iter().enumerate().skip(1) {
            if let Some(suffix) = k.strip_prefix(prefix) {
                let is_text = !suffix.starts_with("visual.") && suffix != "logit_scale";
                let base = sd.get(&format!("{}{suffix}", CLIP_PREFIXES[0]));
                match base {
                    Some(b) if same(b, &t)? => {
                        report.shared_tensors += 1;
                        report.shared_bytes += (t.elem_count() * t.dtype().size_in_bytes()) as u64;
                        t = b.clone();
                    }
                    _ if is_text => text_equal[copy - 1] = false,
                    _ => {}
                }
            }
        }
        entries.push((k.to_string(), t));
    }
    report.shared_text = text_equal;

    // Upcast, converting each distinct storage once.
    let mut converted: HashMap<candle_core::TensorId, Tensor> = HashMap::new();
    let mut out = Vec::with_capacity(entries.len());
    for (k, t) in entries {
        let t = if t.dtype().is_float() && t.dtype() != DType::F32 {
            match converted.get(&t.id()) {
                Some(c) => c.clone(),
                None => {
                    let c = t.to_dtype(DType::F32)?;
                    converted.insert(t.id(), c.clone());
                    c
                }
            }
        } else {
            t
        };
        out.push((k, t));
    }
    Ok((StateDict::new(out, origin), report))
}

/// The preset whose keys and shapes the state dict matches, or the closest one and why not.
pub fn detect_preset(sd: &StateDict) -> Result<ModelConfig, (String, String)> {
    let mut best: Option<(usize, String, String)> = None;
    let kept = without_counters(sd);
    for name in ModelConfig::preset_names() {
        let cfg = ModelConfig::preset(name).unwrap_or_else(ModelConfig::cliport);
        match kept.check(&expected_keys(&cfg)) {
            Ok(()) => return Ok(cfg),
            Err(CheckpointError::Mismatch {
                missing,
                unexpected,
                wrong_shape,
                ..
            }) => {
                let n = missing.len() + unexpected.len() + wrong_shape.len();
                let msg = CheckpointError::Mismatch {
                    source_name: sd.origin().into(),
                    missing,
                    unexpected,
                    wrong_shape,
                }
                .to_string();
                if best.as_ref().is_none_or(|b| n < b.0) {
                    best = Some((n, name.to_string(), msg));
                }
            }
            Err(e) => return Err((name.to_string(), e.to_string())),
        }
    }
    let (_, name, msg) = best.unwrap_or_default();
    Err((name, msg))
}

/// Loads a model from a weight file: with `cfg` given, checks against it; else with the config
/// the file states ([`stated_config`]); else with the preset its keys and shapes match (the
/// first in [`ModelConfig::preset_names`] order: keys cannot tell presets apart that differ
/// only in the input grid or the rotation count, such as `tiny` and `fast`).
pub fn load_cliport(
    path: &Path,
    cfg: Option<&ModelConfig>,
) -> Result<(Cliport, LoadReport), LoadError> {
    load_cliport_on(path, cfg, &Device::Cpu)
}

/// [`load_cliport`] with the weights placed on `device` (the CPU in this build; a CUDA or
/// Metal device where candle is built with that feature). Every tensor the model makes later
/// is made on the device of its weights or input.
pub fn load_cliport_on(
    path: &Path,
    cfg: Option<&ModelConfig>,
    device: &Device,
) -> Result<(Cliport, LoadReport), LoadError> {
    let stated = match cfg {
        Some(_) => None,
        None => stated_config(path)?,
    };
    let sd = read_raw(path)?;
    let cfg = match cfg.or(stated.as_ref()) {
        Some(c) => c.clone(),
        None => detect_preset(&sd).map_err(|(closest, detail)| LoadError::NoPreset {
            path: path.to_path_buf(),
            presets: ModelConfig::preset_names().join(", "),
            closest,
            detail,
        })?,
    };
    let (sd, report) = prepare(sd, &cfg)?;
    let vb = sd.into_var_builder(DType::F32, device);
    let mut model = Cliport::new(&cfg, vb).map_err(|e| LoadError::Build {
        path: path.to_path_buf(),
        source: e,
    })?;
    model.set_shared_text(report.shared_text[0], report.shared_text[1]);
    Ok((model, report))
}

/// What `convert` wrote.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct ConvertReport {
    pub preset: String,
    pub tensors: usize,
    pub bytes: u64,
}

/// Converts a weight file (original `.ckpt` or safetensors) into our safetensors layout: the
/// keys of the matching preset (`preset` given: that one) in state-dict order, floats as f32
/// (or f16 with `f16`, halving the file at ~1e-3 relative precision for the f32 weights),
/// `num_batches_tracked` kept as int64 when present. Written to a temp file, then renamed.
pub fn convert_weights(
    input: &Path,
    output: &Path,
    preset: Option<&str>,
    f16: bool,
) -> Result<ConvertReport, LoadError> {
    let sd = read_raw(input)?;
    let cfg = match preset {
        Some(p) => ModelConfig::preset(p).ok_or_else(|| LoadError::NoPreset {
            path: input.to_path_buf(),
            presets: ModelConfig::preset_names().join(", "),
            closest: p.to_string(),
            detail: format!("unknown preset {p:?}"),
        })?,
        None => detect_preset(&sd).map_err(|(closest, detail)| LoadError::NoPreset {
            path: input.to_path_buf(),
            presets: ModelConfig::preset_names().join(", "),
            closest,
            detail,
        })?,
    };
    without_counters(&sd).check(&expected_keys(&cfg))?;
    let target = if f16 { DType::F16 } else { DType::F32 };
    let mut entries = Vec::new();
    let mut bytes = 0u64;
    for (k, _) in state_dict_keys(&cfg) {
        let Some(t) = sd.get(&k) else { continue };
        let t = if t.dtype().is_float() {
            t.to_dtype(target).map_err(CheckpointError::Candle)?
        } else {
            t.clone()
        };
        bytes += (t.elem_count() * t.dtype().size_in_bytes()) as u64;
        entries.push((k, t));
    }
    let n = entries.len();
    let json = serde_json::to_string_pretty(&cfg).map_err(|e| LoadError::Config {
        path: output.to_path_buf(),
        detail: e.to_string(),
    })?;
    StateDict::new(entries, output.display().to_string())
        .save_safetensors_with(output, HashMap::from([(CONFIG_METADATA.to_string(), json)]))?;
    Ok(ConvertReport {
        preset: cfg.name.clone(),
        tensors: n,
        bytes,
    })
}
