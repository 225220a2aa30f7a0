//! One training step of the CLIPort transporter, and its checkpoints.
//!
//! A checkpoint is a folder written atomically (`<name>.tmp` then renamed):
//! `model.safetensors` (trained tensors and BatchNorm buffers under the original key names,
//! CLIP excluded), `optimizer.safetensors` (AdamW moments), `state.json` (step, settings, where
//! the frozen CLIP comes from). [`load_checkpoint_model`] turns one back into a [`Cliport`].

use super::adamw::{AdamW, AdamWParams};
use super::loss::{pick_loss, place_loss, soft_pick_loss};
use super::params::{FrozenClip, ParamStore};
use super::sample::Sample;
use super::TrainError;
use crate::clip::ClipTokenizer;
use crate::model::input_grid;
use crate::model::{BnMode, Cliport, EncodedInstruction, ModelConfig};
use crate::nn::ops::correlation::{place_logits, CorrelationMethod};
use candle_core::{DType, Device, Tensor};
use candle_nn::VarBuilder;
use serde::{Deserialize, Serialize};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Where the frozen CLIP of a run comes from (recorded in every checkpoint).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ClipSource {
    /// A CLIP safetensors file (OpenAI names); a relative path is relative to the checkpoint.
    File(PathBuf),
    /// A seeded random CLIP (smoke runs only).
    Random { seed: u64 },
}

impl ClipSource {
    fn frozen(&self, base: &Path) -> Result<FrozenClip, TrainError> {
        match self {
            Self::File(p) => FrozenClip::from_file(&resolve(base, p)),
            Self::Random { seed } => Ok(FrozenClip::Random { seed: *seed }),
        }
    }
}

/// `p` relative to the folder `base`, `..` resolved lexically (`base` need not exist yet).
fn resolve(base: &Path, p: &Path) -> PathBuf {
    if p.is_absolute() {
        return p.to_path_buf();
    }
    let mut out = base.to_path_buf();
    for c in p.components() {
        match c {
            std::path::Component::ParentDir => {
                if !out.pop() {
                    out.push("..");
                }
            }
            std::path::Component::CurDir => {}
            other => out.push(other),
        }
    }
    out
}

/// What fixes a run (stored in each checkpoint; `--resume` reuses it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainSettings {
    pub model: ModelConfig,
    pub optim: AdamWParams,
    /// Seed of the initial weights, of the record drawn at each step and of its augmentation.
    pub seed: u64,
    /// The SE(2) augmentation of spec §15.1.
    pub augment: bool,
    pub clip: ClipSource,
    /// The pick label (runs from before this field: one-hot).
    #[serde(default)]
    pub pick_label: PickLabel,
    /// Samples per update (runs from before this field: 1).
    #[serde(default = "one")]
    pub batch: usize,
    /// Seed of the samples drawn and their augmentation, where it is not `seed`: a run started
    /// with [`Trainer::init_from`] mixes in a fingerprint of its parent's weights, so that it
    /// draws new samples instead of replaying its parent's (runs from before this field, and
    /// runs from scratch: `seed`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub draw_seed: Option<u64>,
}

impl TrainSettings {
    /// The seed of the samples this run draws (see [`Self::draw_seed`]).
    pub fn sample_seed(&self) -> u64 {
        self.draw_seed.unwrap_or(self.seed)
    }
}

/// 64-bit FNV-1a of a file's bytes: the fingerprint of a parent run's weights.
fn file_fingerprint(path: &Path) -> Result<u64, TrainError> {
    let bytes = std::fs::read(path).map_err(|e| TrainError::io(path, e))?;
    Ok(crate::checkpoint::fnv1a64_bytes(&bytes))
}

fn one() -> usize {
    1
}

/// Losses and time of one step.
#[derive(Debug, Clone, Serialize)]
pub struct StepStats {
    pub step: u64,
    /// pick + place loss as the original defines them (mean over entries).
    pub loss: f32,
    /// −log p of the expert pick pixel.
    pub pick_nll: f32,
    /// −log p of the expert (rotation, place pixel).
    pub place_nll: f32,
    pub seconds: f64,
    /// Samples in the update (losses and NLLs are means over them).
    pub batch: usize,
}

/// The pick label a run trains on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PickLabel {
    /// One-hot on the cell the expert drew (the original).
    #[default]
    OneHot,
    /// Uniform over every cell the expert could have drawn: the picked object's visible top.
    Soft,
}

#[derive(Serialize, Deserialize)]
struct StateFile {
    format: String,
    step: u64,
    /// Samples trained on so far (absent in runs from before batches: one per step).
    #[serde(default)]
    samples: Option<u64>,
    settings: TrainSettings,
}

const STATE_FORMAT: &str = "cliport-train-checkpoint/1";
pub use crate::bundle::{
    is_checkpoint_folder, CHECKPOINT_MODEL, CHECKPOINT_OPTIMIZER, CHECKPOINT_STATE,
};

/// The transporter being trained, its optimiser and step counter.
pub struct Trainer {
    settings: TrainSettings,
    store: ParamStore,
    /// The network being trained (its weights are the store's variables).
    model: Cliport,
    opt: AdamW,
    step: u64,
    /// Samples trained on so far (the index of the next one to draw).
    samples: u64,
    /// BatchNorm statistics while training (batch statistics, as the original trains).
    bn: BnMode,
    tokenizer: ClipTokenizer,
    text: HashMap<String, EncodedInstruction>,
}

impl Trainer {
    /// A fresh run: initial weights from the seed; `base` resolves a relative CLIP path.
    pub fn new(settings: TrainSettings, base: &Path) -> Result<Self, TrainError> {
        Self::build(settings, base, None, (0, 0), None)
    }

    fn build(
        settings: TrainSettings,
        base: &Path,
        weights: Option<HashMap<String, Tensor>>,
        (step, samples): (u64, u64),
        optim: Option<HashMap<String, Tensor>>,
    ) -> Result<Self, TrainError> {
        if settings.batch == 0 {
            return Err(TrainError::Data("a batch needs at least one sample".into()));
        }
        let store = ParamStore::transporter(settings.clip.frozen(base)?, settings.seed);
        if let Some(w) = weights {
            store.load(w)?;
        }
        // Built once: it creates every variable, and its tensors are views of the variables
        // (updated in place by the optimiser), so the same network serves every step.
        let mut model = Cliport::new(&settings.model, store.var_builder())?;
        // Every semantic stream holds the same frozen CLIP.
        model.set_shared_text(true, true);
        let mut opt = AdamW::new(store.vars(), settings.optim)?;
        if let Some(o) = optim {
            opt.restore(&o, step)?;
        }
        Ok(Self {
            settings,
            store,
            model,
            opt,
            step,
            samples,
            bn: BnMode::Batch,
            tokenizer: ClipTokenizer::bundled()?,
            text: HashMap::new(),
        })
    }

    pub fn settings(&self) -> &TrainSettings {
        &self.settings
    }

    /// Changes the learning rate from the next step on (kept in the next checkpoints).
    pub fn set_lr(&mut self, lr: f64) {
        self.settings.optim.lr = lr;
        self.opt.set_lr(lr);
    }

    /// Steps taken so far.
    pub fn step(&self) -> u64 {
        self.step
    }

    /// Samples trained on so far: the index of the next sample to draw.
    pub fn samples(&self) -> u64 {
        self.samples
    }

    /// Changes the batch size from the next step on (kept in the next checkpoints).
    pub fn set_batch(&mut self, batch: usize) -> Result<(), TrainError> {
        if batch == 0 {
            return Err(TrainError::Data("a batch needs at least one sample".into()));
        }
        self.settings.batch = batch;
        Ok(())
    }

    /// The BatchNorm statistics the training forward uses: [`BnMode::Batch`] (the default, as
    /// the original trains: each sample normalised with its own statistics) or
    /// [`BnMode::Running`] (the stored running statistics; for tests and diagnostics).
    pub fn set_bn_mode(&mut self, bn: BnMode) {
        self.bn = bn;
    }

    /// Changes the pick label from the next step on (kept in the next checkpoints).
    pub fn set_pick_label(&mut self, label: PickLabel) {
        self.settings.pick_label = label;
    }

    pub fn store(&self) -> &ParamStore {
        &self.store
    }

    /// A detached copy of the current network, for evaluation.
    pub fn inference_model(&self) -> Result<Cliport, TrainError> {
        let map: HashMap<String, Tensor> = self.store.full_state()?.into_iter().collect();
        let mut m = Cliport::new(
            &self.settings.model,
            VarBuilder::from_tensors(map, DType::F32, &Device::Cpu),
        )?;
        m.set_shared_text(true, true);
        Ok(m)
    }

    fn encoded(&mut self, instruction: &str) -> Result<EncodedInstruction, TrainError> {
        if let Some(e) = self.text.get(instruction) {
            return Ok(e.clone());
        }
        let ids = self.tokenizer.encode(instruction)?;
        let n = ids.len();
        let e = self
            .model
            .encode(&Tensor::from_vec(ids, (1, n), &Device::Cpu)?)?;
        self.text.insert(instruction.to_string(), e.clone());
        Ok(e)
    }

    /// Losses of a batch without updating anything.
    pub fn evaluate(&mut self, batch: &[Sample]) -> Result<StepStats, TrainError> {
        let t = Instant::now();
        let (loss, pick_nll, place_nll) = self.losses(batch)?;
        Ok(StepStats {
            step: self.step,
            loss: loss.to_scalar()?,
            pick_nll,
            place_nll,
            seconds: t.elapsed().as_secs_f64(),
            batch: batch.len(),
        })
    }

    /// The sentence features of each sample's instruction (encoded once per instruction).
    fn encode_batch(&mut self, batch: &[Sample]) -> Result<Vec<EncodedInstruction>, TrainError> {
        batch.iter().map(|s| self.encoded(&s.instruction)).collect()
    }

    /// The batch's loss (mean over its samples of pick + place loss) and mean NLLs. Every
    /// sample gets exactly the logits it would get alone: the network runs once on the whole
    /// batch, with one sentence feature per sample and per-sample BatchNorm statistics.
    fn losses(&mut self, batch: &[Sample]) -> Result<(Tensor, f32, f32), TrainError> {
        let enc = self.encode_batch(batch)?;
        let n = batch.len();
        let (sum, pick_nll, place_nll) = self.shard_losses(batch, &enc, n)?;
        Ok((sum, pick_nll / n as f32, place_nll / n as f32))
    }

    /// How many shards a batch of `n` is split into: one per kernel thread, at most one per
    /// sample.
    fn shards(&self, n: usize) -> usize {
        crate::threads::kernel_threads().min(n).max(1)
    }

    /// The part `shard` of a batch of `of` samples contributes to the batch's mean loss
    /// (Σ over the shard's samples of pick + place loss, / `of`), and the shard's summed NLLs.
    fn shard_losses(
        &self,
        shard: &[Sample],
        enc: &[EncodedInstruction],
        of: usize,
    ) -> Result<(Tensor, f32, f32), TrainError> {
        if shard.is_empty() || enc.len() != shard.len() {
            return Err(TrainError::Data("an empty batch".into()));
        }
        let stride = self.settings.model.obs_stride;
        let (h, w) = self.settings.model.in_shape;
        let mut pixels = Vec::with_capacity(shard.len() * h * w * 6);
        for s in shard {
            pixels.extend_from_slice(&input_grid::model_input(&s.image, stride)?);
        }
        let b = shard.len();
        let img = Tensor::from_vec(pixels, (b, h, w, 6), &Device::Cpu)?
            .permute((0, 3, 1, 2))?
            .contiguous()?;
        let cat = |f: fn(&EncodedInstruction) -> &Tensor| {
            Tensor::cat(&enc.iter().map(f).collect::<Vec<_>>(), 0)
        };
        let (la, lk, lq) = (cat(|e| &e.attention)?, cat(|e| &e.key)?, cat(|e| &e.query)?);
        let picks: Vec<_> = shard
            .iter()
            .map(|s| input_grid::to_model(s.pick, stride))
            .collect();
        // Training mode: every BatchNorm normalises with the statistics of its own sample.
        let model = &self.model;
        let pick = model.attention.forward_batch(&img, &la, self.bn)?;
        let f = model
            .transport
            .features_batch(&img, &picks, &lk, &lq, self.bn)?;
        let r = self.settings.model.n_rotations;
        let pad = self.settings.model.pad_size();
        let mut total: Option<Tensor> = None;
        let (mut pick_nll, mut place_nll) = (0f32, 0f32);
        for (i, s) in shard.iter().enumerate() {
            let pl = match &s.pick_cells {
                Some(cells) if self.settings.pick_label == PickLabel::Soft => {
                    let cells = input_grid::cells_to_model(cells, stride, w);
                    soft_pick_loss(&pick.get(i)?, &cells)?
                }
                None if self.settings.pick_label == PickLabel::Soft => {
                    return Err(TrainError::Data(format!(
                        "a soft pick label needs the pick's cells, which record {} of {} (seed {}) lacks",
                        s.origin.2, s.origin.0, s.origin.1
                    )))
                }
                _ => pick_loss(&pick.get(i)?, picks[i].row, picks[i].col)?,
            };
            let place = place_logits(
                &f.key.narrow(0, i, 1)?,
                &f.kernel.narrow(0, i * r, r)?,
                pad,
                // Float32 transforms: twice as fast as acting's float64 ones, and as close to
                // the direct sum as candle's own float32 convolution.
                CorrelationMethod::Fft32,
            )?;
            let place_px = input_grid::to_model(s.place, stride);
            let ql = place_loss(&place, s.rot, place_px.row, place_px.col)?;
            pick_nll += pl.nll;
            place_nll += ql.nll;
            let l = (pl.loss + ql.loss)?;
            total = Some(match total {
                None => l,
                Some(t) => (t + l)?,
            });
        }
        let total = total.ok_or_else(|| TrainError::Data("an empty batch".into()))?;
        Ok(((total / of as f64)?, pick_nll, place_nll))
    }

    /// The gradients of the batch's loss, by trainable variable name (tests, diagnostics),
    /// computed as [`Self::train_batch`] computes them (sharded across the kernel threads).
    pub fn gradients(&mut self, batch: &[Sample]) -> Result<HashMap<String, Tensor>, TrainError> {
        let parts = self.shard_gradients(batch)?;
        let mut out = HashMap::new();
        for (name, var) in self.store.vars() {
            let mut sum: Option<Tensor> = None;
            for g in parts.iter().filter_map(|p| p.0.get(var.as_tensor())) {
                sum = Some(match sum {
                    None => g.detach(),
                    Some(s) => (s + g)?,
                });
            }
            if let Some(g) = sum {
                out.insert(name, g);
            }
        }
        Ok(out)
    }

    /// One AdamW update on one sample (batch size 1, as the original).
    pub fn train_step(&mut self, s: &Sample) -> Result<StepStats, TrainError> {
        self.train_batch(std::slice::from_ref(s))
    }

    /// One AdamW update on the mean loss of a batch of samples.
    ///
    /// With more than one kernel thread (`--threads`) and more than one sample, the batch is
    /// split into consecutive shards, one per thread: each thread runs forward and backward on
    /// its shard with single-threaded kernels, and the update sums the shards' gradients. The
    /// samples share nothing inside the network (per-sample BatchNorm statistics), so this is
    /// the same gradient as one pass over the batch, up to the order of float additions.
    pub fn train_batch(&mut self, batch: &[Sample]) -> Result<StepStats, TrainError> {
        let t = Instant::now();
        let parts = self.shard_gradients(batch)?;
        let stores: Vec<&candle_core::backprop::GradStore> = parts.iter().map(|p| &p.0).collect();
        self.opt.step_sum(&stores)?;
        let (mut loss, mut pick_nll, mut place_nll) = (0f32, 0f32, 0f32);
        for (_, l, p, q) in &parts {
            loss += l;
            pick_nll += p;
            place_nll += q;
        }
        let n = batch.len();
        self.step += 1;
        self.samples += n as u64;
        Ok(StepStats {
            step: self.step,
            loss,
            pick_nll: pick_nll / n as f32,
            place_nll: place_nll / n as f32,
            seconds: t.elapsed().as_secs_f64(),
            batch: n,
        })
    }

    /// Forward and backward of a batch, split into [`Self::shards`] consecutive shards run on
    /// as many threads: per shard its gradients, its part of the mean loss and its summed NLLs.
    #[allow(clippy::type_complexity)]
    fn shard_gradients(
        &mut self,
        batch: &[Sample],
    ) -> Result<Vec<(candle_core::backprop::GradStore, f32, f32, f32)>, TrainError> {
        let enc = self.encode_batch(batch)?;
        let n = batch.len();
        let shards = self.shards(n);
        let per = n.div_ceil(shards).max(1);
        let this = &*self;
        if shards <= 1 {
            return Ok(vec![this.shard_step(batch, &enc, n)?]);
        }
        let parts: Vec<Result<_, TrainError>> = std::thread::scope(|scope| {
            let jobs: Vec<_> = batch
                .chunks(per)
                .zip(enc.chunks(per))
                .map(|(shard, e)| {
                    scope.spawn(move || {
                        crate::threads::with_kernel_threads(1, || this.shard_step(shard, e, n))
                    })
                })
                .collect();
            jobs.into_iter()
                .map(|j| {
                    j.join().unwrap_or_else(|_| {
                        Err(TrainError::Data(
                            "a training shard's thread panicked".into(),
                        ))
                    })
                })
                .collect()
        });
        parts.into_iter().collect()
    }

    /// Forward and backward of one shard of a batch of `of`: its gradients, its part of the
    /// mean loss, and its summed NLLs.
    fn shard_step(
        &self,
        shard: &[Sample],
        enc: &[EncodedInstruction],
        of: usize,
    ) -> Result<(candle_core::backprop::GradStore, f32, f32, f32), TrainError> {
        let (loss, p, q) = self.shard_losses(shard, enc, of)?;
        let grads = loss.backward()?;
        Ok((grads, loss.to_scalar()?, p, q))
    }

    /// Writes the checkpoint folder `dir` atomically (an existing one is replaced).
    pub fn save(&self, dir: &Path) -> Result<(), TrainError> {
        let tmp = sibling(dir, "tmp");
        let _ = std::fs::remove_dir_all(&tmp);
        let written = self.write_checkpoint_files(&tmp);
        // A failed write (a full disk, …) leaves nothing behind, not even the temporary folder.
        if written.is_err() {
            let _ = std::fs::remove_dir_all(&tmp);
        }
        written?;
        replace_dir(&tmp, dir)
    }

    /// The checkpoint's files, written into the (new) folder `tmp`.
    fn write_checkpoint_files(&self, tmp: &Path) -> Result<(), TrainError> {
        std::fs::create_dir_all(tmp).map_err(|e| TrainError::io(tmp, e))?;
        let model: HashMap<String, Tensor> = self.store.trained_state()?.into_iter().collect();
        let save = |map: &HashMap<String, Tensor>, name: &str| {
            let path = tmp.join(name);
            candle_core::safetensors::save(map, &path)
                .map_err(|source| TrainError::Write { path, source })
        };
        save(&model, CHECKPOINT_MODEL)?;
        save(&self.opt.state(), CHECKPOINT_OPTIMIZER)?;
        let state = StateFile {
            format: STATE_FORMAT.into(),
            step: self.step,
            samples: Some(self.samples),
            settings: self.settings.clone(),
        };
        let json =
            serde_json::to_string_pretty(&state).map_err(|e| TrainError::Data(e.to_string()))?;
        let state_path = tmp.join(CHECKPOINT_STATE);
        std::fs::write(&state_path, json).map_err(|e| TrainError::io(&state_path, e))
    }

    /// A fresh run (step 0, fresh optimiser) whose initial trainable weights are those of
    /// another run's checkpoint folder: fine-tuning on other data or over another frozen CLIP.
    /// The checkpoint must be of the same network (`settings.model`, CLIP aside).
    ///
    /// `ckpt` may also be a weights folder (`config.json` + `model.safetensors`, as `cliport
    /// export` writes and `weights/` ships): its trained tensors start the run (its CLIP copies
    /// are ignored: the run's frozen CLIP is `settings.clip`).
    pub fn init_from(
        settings: TrainSettings,
        base: &Path,
        ckpt: &Path,
    ) -> Result<Self, TrainError> {
        let mut theirs = Self::model_of_checkpoint(ckpt)?;
        theirs.clip = settings.model.clip.clone();
        if theirs != settings.model {
            return Err(TrainError::BadCheckpoint {
                path: ckpt.to_path_buf(),
                why: format!(
                    "it holds a `{}` network ({} rotations, grid {:?}), not this run's `{}` ({} rotations, grid {:?})",
                    theirs.name,
                    theirs.n_rotations,
                    theirs.in_shape,
                    settings.model.name,
                    settings.model.n_rotations,
                    settings.model.in_shape
                ),
            });
        }
        let model_file = ckpt.join(CHECKPOINT_MODEL);
        let weights = read_map(&model_file)?
            .into_iter()
            .filter(|(k, _)| super::params::clip_key(k).is_none())
            .collect();
        // A child run draws from its own stream: the parent's weights, which are different
        // after every update, decide it together with the run's seed.
        let mut settings = settings;
        let parent = file_fingerprint(&model_file)?;
        settings.draw_seed = Some(settings.seed.rotate_left(29) ^ parent);
        Self::build(settings, base, Some(weights), (0, 0), None)
    }

    /// The network configuration a checkpoint folder was trained with (or a weights folder's
    /// `config.json`).
    pub fn model_of_checkpoint(ckpt: &Path) -> Result<ModelConfig, TrainError> {
        let bundle_config = ckpt.join(crate::model::load::BUNDLE_CONFIG);
        if !ckpt.join(CHECKPOINT_STATE).exists() && bundle_config.is_file() {
            let text = std::fs::read_to_string(&bundle_config)
                .map_err(|e| TrainError::io(&bundle_config, e))?;
            return serde_json::from_str(&text).map_err(|e| TrainError::BadCheckpoint {
                path: bundle_config,
                why: format!("not a model config: {e}"),
            });
        }
        Ok(read_state(ckpt)?.settings.model)
    }

    /// Continues from a checkpoint folder written by [`Self::save`].
    pub fn resume(dir: &Path) -> Result<Self, TrainError> {
        let state = read_state(dir)?;
        let weights = read_map(&dir.join(CHECKPOINT_MODEL))?;
        let optim = read_map(&dir.join(CHECKPOINT_OPTIMIZER))?;
        let samples = state.samples.unwrap_or(state.step);
        Self::build(
            state.settings,
            dir,
            Some(weights),
            (state.step, samples),
            Some(optim),
        )
    }
}

fn read_state(dir: &Path) -> Result<StateFile, TrainError> {
    let p = dir.join(CHECKPOINT_STATE);
    let text = std::fs::read_to_string(&p).map_err(|e| TrainError::io(&p, e))?;
    let state: StateFile = serde_json::from_str(&text).map_err(|e| TrainError::BadCheckpoint {
        path: p.clone(),
        why: e.to_string(),
    })?;
    if state.format != STATE_FORMAT {
        return Err(TrainError::BadCheckpoint {
            path: p,
            why: format!("format `{}`, expected `{STATE_FORMAT}`", state.format),
        });
    }
    Ok(state)
}

fn read_map(p: &Path) -> Result<HashMap<String, Tensor>, TrainError> {
    if !p.exists() {
        return Err(TrainError::BadCheckpoint {
            path: p.to_path_buf(),
            why: "file missing".into(),
        });
    }
    Ok(candle_core::safetensors::load(p, &Device::Cpu)?)
}

/// The step a checkpoint folder was saved at.
pub fn checkpoint_step(dir: &Path) -> Result<u64, TrainError> {
    Ok(read_state(dir)?.step)
}

/// A checkpoint folder's settings, step and every tensor of its network (frozen CLIP copies
/// included) under the original key names.
pub fn load_checkpoint_state(
    dir: &Path,
) -> Result<
    (
        TrainSettings,
        u64,
        std::collections::BTreeMap<String, Tensor>,
    ),
    TrainError,
> {
    let state = read_state(dir)?;
    let store = ParamStore::transporter(state.settings.clip.frozen(dir)?, state.settings.seed);
    store.load(read_map(&dir.join(CHECKPOINT_MODEL))?)?;
    Cliport::new(&state.settings.model, store.var_builder())?;
    Ok((state.settings, state.step, store.full_state()?))
}

/// The network of a checkpoint folder, ready for inference (its config's BatchNorm mode).
pub fn load_checkpoint_model(dir: &Path) -> Result<Cliport, TrainError> {
    let (settings, _, full) = load_checkpoint_state(dir)?;
    let map: HashMap<String, Tensor> = full.into_iter().collect();
    let mut m = Cliport::new(
        &settings.model,
        VarBuilder::from_tensors(map, DType::F32, &Device::Cpu),
    )?;
    m.set_shared_text(true, true);
    Ok(m)
}

fn sibling(dir: &Path, ext: &str) -> PathBuf {
    let mut name = dir
        .file_name()
        .map(|n| n.to_os_string())
        .unwrap_or_default();
    name.push(format!(".{ext}"));
    dir.with_file_name(name)
}

/// Moves the finished folder `tmp` to `dir`, replacing an existing `dir` without leaving a
/// half-written one behind.
pub fn replace_dir(tmp: &Path, dir: &Path) -> Result<(), TrainError> {
    let old = sibling(dir, "old");
    let _ = std::fs::remove_dir_all(&old);
    if dir.exists() {
        std::fs::rename(dir, &old).map_err(|e| TrainError::io(dir, e))?;
    }
    std::fs::rename(tmp, dir).map_err(|e| TrainError::io(dir, e))?;
    let _ = std::fs::remove_dir_all(&old);
    Ok(())
}
