//! The parameters of a network under training, served to the model code through a candle
//! `VarBuilder` backend: trainable tensors are `Var`s (created on first request with their
//! [`init_tensor`] value), frozen ones (the CLIP copies of the transporter, BatchNorm running
//! statistics) are plain constants, so no gradient is ever computed for them.
//!
//! Model code derives tensors from its weights at build time (folded BatchNorms, matrix views
//! of convolutions), so after every optimiser update the network is rebuilt from the same store
//! (cheap: it only re-derives views of the current `Var`s).

use super::init::{init_tensor, is_buffer, InitStyle};
use super::TrainError;
use candle_core::{DType, Device, Result, Shape, Tensor, Var};
use candle_nn::var_builder::SimpleBackend;
use candle_nn::{Init, VarBuilder};
use std::collections::{BTreeMap, HashMap};
use std::path::Path;
use std::sync::{Arc, Mutex};

/// Where the frozen CLIP of every semantic stream comes from.
#[derive(Debug, Clone)]
pub enum FrozenClip {
    /// One CLIP state dict (OpenAI key names, no prefix) shared by all copies.
    Weights(Arc<HashMap<String, Tensor>>),
    /// A seeded random CLIP (tests and smoke runs only: it knows nothing).
    Random { seed: u64 },
    /// Nothing is frozen: every tensor, CLIP included, is trained (contrastive pretraining).
    None,
}

impl FrozenClip {
    /// Reads a CLIP safetensors file (OpenAI names), as written by `cliport pretrain-clip`, or
    /// the CLIP inside CLIPort weights (a bundle's `model.safetensors`: the attention stream's
    /// copy, under `attention.attn_stream_two.clip_rn50.`).
    pub fn from_file(path: &Path) -> std::result::Result<Self, TrainError> {
        let sd = crate::checkpoint::read_weights(path)?.upcast_f32()?;
        let mut map: HashMap<String, Tensor> =
            sd.iter().map(|(k, t)| (k.to_string(), t.clone())).collect();
        if map.keys().any(|k| k.starts_with(CLIPORT_CLIP_PREFIX)) {
            map = map
                .into_iter()
                .filter_map(|(k, t)| {
                    k.strip_prefix(CLIPORT_CLIP_PREFIX)
                        .map(|c| (c.to_string(), t))
                })
                .collect();
        }
        Ok(Self::Weights(Arc::new(map)))
    }
}

#[derive(Default)]
struct Tables {
    trainable: BTreeMap<String, Var>,
    buffers: BTreeMap<String, Tensor>,
    frozen: BTreeMap<String, Tensor>,
}

struct Inner {
    tables: Mutex<Tables>,
    clip: FrozenClip,
    seed: u64,
    style: fn(&str) -> InitStyle,
    /// Values to use instead of the initial ones (a resumed checkpoint), by full name.
    preset: Mutex<HashMap<String, Tensor>>,
}

/// The parameter store (cheap to clone: shared).
#[derive(Clone)]
pub struct ParamStore {
    inner: Arc<Inner>,
}

/// Where CLIPort weights keep the attention stream's CLIP.
pub const CLIPORT_CLIP_PREFIX: &str = "attention.attn_stream_two.clip_rn50.";

/// The CLIP key of a transporter tensor name: the part after `clip_rn50.`.
pub fn clip_key(name: &str) -> Option<&str> {
    name.find("clip_rn50.")
        .map(|i| &name[i + "clip_rn50.".len()..])
}

fn transporter_style(name: &str) -> InitStyle {
    if clip_key(name).is_some() {
        InitStyle::Clip
    } else {
        InitStyle::Torch
    }
}

fn clip_style(_: &str) -> InitStyle {
    InitStyle::Clip
}

impl ParamStore {
    /// A store for the CLIPort transporter: CLIP copies (`…clip_rn50.…`) from `clip`.
    pub fn transporter(clip: FrozenClip, seed: u64) -> Self {
        Self::with_style(clip, seed, transporter_style)
    }

    /// A store for a CLIP trained from scratch (every tensor trainable).
    pub fn clip(seed: u64) -> Self {
        Self::with_style(FrozenClip::None, seed, clip_style)
    }

    fn with_style(clip: FrozenClip, seed: u64, style: fn(&str) -> InitStyle) -> Self {
        Self {
            inner: Arc::new(Inner {
                tables: Mutex::new(Tables::default()),
                clip,
                seed,
                style,
                preset: Mutex::new(HashMap::new()),
            }),
        }
    }

    /// A `VarBuilder` over this store (f32, CPU).
    pub fn var_builder(&self) -> VarBuilder<'static> {
        VarBuilder::from_backend(Box::new(self.clone()), DType::F32, Device::Cpu)
    }

    /// The trainable variables by name, in name order.
    pub fn vars(&self) -> Vec<(String, Var)> {
        let t = self.lock();
        t.trainable
            .iter()
            .map(|(k, v)| (k.clone(), v.clone()))
            .collect()
    }

    /// Number of trainable scalars.
    pub fn trainable_count(&self) -> usize {
        self.lock().trainable.values().map(|v| v.elem_count()).sum()
    }

    /// Trainable values and buffers (everything but the frozen CLIP), detached copies.
    pub fn trained_state(&self) -> Result<BTreeMap<String, Tensor>> {
        let t = self.lock();
        let mut out = BTreeMap::new();
        for (k, v) in &t.trainable {
            out.insert(k.clone(), v.as_tensor().detach().copy()?);
        }
        for (k, v) in &t.buffers {
            out.insert(k.clone(), v.clone());
        }
        Ok(out)
    }

    /// Every tensor the model has asked for (trainable, buffers, frozen), detached.
    pub fn full_state(&self) -> Result<BTreeMap<String, Tensor>> {
        let mut out = self.trained_state()?;
        let t = self.lock();
        for (k, v) in &t.frozen {
            out.insert(k.clone(), v.clone());
        }
        Ok(out)
    }

    /// Values (by full name) that replace the initial ones: before the model is first built
    /// they become the starting values; variables that already exist are overwritten.
    pub fn load(&self, values: HashMap<String, Tensor>) -> Result<()> {
        let t = self.lock();
        for (k, v) in &values {
            if let Some(var) = t.trainable.get(k) {
                var.set(&v.to_dtype(DType::F32)?)?;
            }
        }
        drop(t);
        self.inner.preset.lock().map_err(poisoned)?.extend(values);
        Ok(())
    }

    /// A buffer's current value (BatchNorm running statistics), once the model has asked for it.
    pub fn buffer(&self, name: &str) -> Option<Tensor> {
        self.lock().buffers.get(name).cloned()
    }

    /// Replaces a buffer the model has asked for (same shape); the next build reads it.
    pub fn set_buffer(&self, name: &str, value: Tensor) -> Result<()> {
        let mut t = self.lock();
        match t.buffers.get(name) {
            Some(old) if old.dims() == value.dims() => {
                t.buffers.insert(name.to_string(), value.detach());
                Ok(())
            }
            Some(old) => candle_core::bail!(
                "{name}: a buffer of shape {:?} cannot take {:?}",
                old.dims(),
                value.dims()
            ),
            None => candle_core::bail!("{name}: no such buffer in the parameter store"),
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Tables> {
        // A poisoned lock only means another thread panicked mid-insert; the maps stay usable.
        self.inner.tables.lock().unwrap_or_else(|e| e.into_inner())
    }

    fn fetch(&self, shape: &Shape, name: &str) -> Result<Tensor> {
        let dims = shape.dims();
        let check = |t: Tensor, from: &str| -> Result<Tensor> {
            if t.dims() != dims {
                candle_core::bail!(
                    "{name}: {from} has shape {:?}, the model expects {dims:?}",
                    t.dims()
                );
            }
            Ok(t)
        };
        let mut t = self.lock();
        if let Some(v) = t.trainable.get(name) {
            return check(v.as_tensor().clone(), "the stored variable");
        }
        if let Some(v) = t.buffers.get(name).or_else(|| t.frozen.get(name)) {
            return check(v.clone(), "the stored tensor");
        }
        let preset = self
            .inner
            .preset
            .lock()
            .map_err(poisoned)?
            .get(name)
            .cloned();
        let fresh = |seed_name: &str| {
            init_tensor(seed_name, dims, self.inner.seed, (self.inner.style)(name))
        };
        let frozen_clip = clip_key(name).filter(|_| !matches!(self.inner.clip, FrozenClip::None));
        if let Some(ck) = frozen_clip {
            let v = match &self.inner.clip {
                FrozenClip::Weights(map) => match map.get(ck) {
                    Some(v) => check(v.to_dtype(DType::F32)?, "the frozen CLIP file")?,
                    None => candle_core::bail!("{name}: the frozen CLIP weights have no `{ck}`; is it a CLIP of this config?"),
                },
                // Keyed by the CLIP name, so all copies are the same CLIP.
                _ => init_tensor(ck, dims, self.inner.seed, InitStyle::Clip)?,
            };
            t.frozen.insert(name.to_string(), v.clone());
            return Ok(v);
        }
        let value = match preset {
            Some(p) => check(p.to_dtype(DType::F32)?, "the loaded checkpoint")?,
            None => fresh(name)?,
        };
        if is_buffer(name) {
            t.buffers.insert(name.to_string(), value.clone());
            return Ok(value);
        }
        let var = Var::from_tensor(&value)?;
        t.trainable.insert(name.to_string(), var.clone());
        Ok(var.as_tensor().clone())
    }
}

fn poisoned<T>(_: std::sync::PoisonError<T>) -> candle_core::Error {
    candle_core::Error::Msg("parameter store lock poisoned".into())
}

impl SimpleBackend for ParamStore {
    fn get(&self, s: Shape, name: &str, _h: Init, dtype: DType, _dev: &Device) -> Result<Tensor> {
        self.fetch(&s, name)?.to_dtype(dtype)
    }

    fn get_unchecked(&self, name: &str, dtype: DType, _dev: &Device) -> Result<Tensor> {
        let t = self.lock();
        let v = t
            .trainable
            .get(name)
            .map(|v| v.as_tensor().clone())
            .or_else(|| t.buffers.get(name).cloned())
            .or_else(|| t.frozen.get(name).cloned());
        match v {
            Some(v) => v.to_dtype(dtype),
            None => candle_core::bail!(
                "{name}: not in the parameter store (request it with a shape first)"
            ),
        }
    }

    fn contains_tensor(&self, _name: &str) -> bool {
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clip_is_frozen_the_rest_trainable() {
        let store = ParamStore::transporter(FrozenClip::Random { seed: 1 }, 3);
        let vb = store.var_builder();
        let a = vb
            .pp("attention.attn_stream_two.clip_rn50")
            .get((4, 4), "text_projection")
            .unwrap();
        let b = vb
            .pp("transport.key_stream_two.clip_rn50")
            .get((4, 4), "text_projection")
            .unwrap();
        let w = vb
            .pp("attention.attn_stream_one.conv1.0")
            .get((4, 6, 3, 3), "weight")
            .unwrap();
        let rm = vb
            .pp("attention.attn_stream_two.up1.conv.double_conv.1")
            .get(4, "running_mean")
            .unwrap();
        assert!(!a.is_variable() && !rm.is_variable());
        assert!(w.is_variable());
        let d = (a - b)
            .unwrap()
            .abs()
            .unwrap()
            .sum_all()
            .unwrap()
            .to_scalar::<f32>()
            .unwrap();
        assert_eq!(d, 0.0, "every CLIP copy is the same CLIP");
        let names: Vec<String> = store.vars().into_iter().map(|(n, _)| n).collect();
        assert_eq!(
            names,
            vec!["attention.attn_stream_one.conv1.0.weight".to_string()]
        );
        // Asking again returns the same variable.
        let w2 = vb
            .pp("attention.attn_stream_one.conv1.0")
            .get((4, 6, 3, 3), "weight")
            .unwrap();
        assert_eq!(w.id(), w2.id());
        assert!(vb
            .pp("attention.attn_stream_one.conv1.0")
            .get((4, 6, 1, 1), "weight")
            .is_err());
    }
}
