//! BatchNorm statistics of a frozen CLIP measured on CLIPort's own inputs.
//!
//! A tabletop CLIP is pretrained on crops of single objects and two-object scenes; the semantic
//! streams feed it whole observations (padded to a square, on the model's grid), whose
//! statistics differ (means up to 2 σ away, variances up to 9×). The original trains with
//! CLIP's BatchNorms in batch-statistics mode; a frozen tower can instead get its running
//! statistics recomputed over training observations, as [`calibrate_on_observations`] does:
//! the pooled mean and variance of every BatchNorm's input over those observations.

use super::TrainError;
use crate::clip::{BatchStats, Clip, ClipConfig};
use crate::model::{input_grid, preprocess};
use crate::vocab::Observation;
use candle_core::{DType, Device, Tensor};
use std::collections::{BTreeMap, HashMap};

/// The semantic stream's CLIP input of observations on a grid of stride `stride`: RGB padded
/// to a square (as the attention stream pads) and CLIP-normalised, `[B, 3, S, S]`.
pub fn clip_inputs(obs: &[&Observation], stride: usize) -> Result<Tensor, TrainError> {
    let mut imgs = Vec::with_capacity(obs.len());
    for o in obs {
        let hwc = o.to_input_hwc();
        let grid = input_grid::model_input(&hwc, stride)?;
        let s = stride.max(1);
        let (h, w) = (crate::vocab::OBS_H / s, crate::vocab::OBS_W / s);
        let t = Tensor::from_slice(&grid, (h, w, 6), &Device::Cpu)?
            .permute((2, 0, 1))?
            .unsqueeze(0)?;
        let side = h.max(w);
        let (pr, pc) = ((side - h) / 2, (side - w) / 2);
        let t = t.pad_with_zeros(2, pr, pr)?.pad_with_zeros(3, pc, pc)?;
        imgs.push(t);
    }
    Ok(preprocess::clip_rgb(&Tensor::cat(&imgs, 0)?.contiguous()?)?)
}

/// `state` (a CLIP state dict, OpenAI key names) with every BatchNorm's running mean and
/// variance replaced by the pooled statistics of its input over `obs`, taken `batch`
/// observations at a time through the image tower's prepool (the maps the semantic stream
/// reads). Returns the new state and the number of BatchNorms recalibrated.
pub fn calibrate_on_observations(
    cfg: &ClipConfig,
    state: &HashMap<String, Tensor>,
    obs: &[&Observation],
    stride: usize,
    batch: usize,
) -> Result<(BTreeMap<String, Tensor>, usize), TrainError> {
    if obs.is_empty() {
        return Err(TrainError::Data("no observations to calibrate on".into()));
    }
    let stats = BatchStats::new();
    let vb = candle_nn::VarBuilder::from_tensors(state.clone(), DType::F32, &Device::Cpu);
    let clip = Clip::new_training(cfg, vb, &stats)?;
    // Per BatchNorm: Σ count, Σ count·mean, Σ count·E[x²].
    let mut acc: BTreeMap<String, (f64, Tensor, Tensor)> = BTreeMap::new();
    for chunk in obs.chunks(batch.max(1)) {
        clip.prepool(&clip_inputs(chunk, stride)?)?;
        for s in stats.take() {
            let n = s.count as f64;
            let mean = s.mean.to_dtype(DType::F64)?;
            // The reported variance is unbiased: E[x²] − mean² = var·(n−1)/n.
            let ex2 = ((s.var.to_dtype(DType::F64)? * ((n - 1.0) / n))? + mean.sqr()?)?;
            let (m, e) = ((&mean * n)?, (ex2 * n)?);
            match acc.get_mut(&s.prefix) {
                Some(a) => {
                    a.0 += n;
                    a.1 = (&a.1 + m)?;
                    a.2 = (&a.2 + e)?;
                }
                None => {
                    acc.insert(s.prefix.clone(), (n, m, e));
                }
            }
        }
    }
    let mut out: BTreeMap<String, Tensor> =
        state.iter().map(|(k, v)| (k.clone(), v.clone())).collect();
    for (prefix, (n, m, e)) in &acc {
        let mean = (m / *n)?;
        let var = ((e / *n)? - mean.sqr()?)?.relu()?;
        let var = (var * (*n / (*n - 1.0).max(1.0)))?;
        for (what, t) in [("running_mean", mean), ("running_var", var)] {
            let key = format!("{prefix}.{what}");
            let old = state.get(&key).ok_or_else(|| {
                TrainError::Data(format!("the CLIP state has no `{key}` to recalibrate"))
            })?;
            out.insert(key, t.to_dtype(old.dtype())?);
        }
    }
    Ok((out, acc.len()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::WorldView;
    use crate::tasks::{make_task_in, Split};

    fn observations(n: u64) -> Vec<Observation> {
        let mut task = make_task_in("put-block-in-bowl-seen-colors", Split::Train).unwrap();
        (0..n)
            .map(|seed| {
                let mut w = crate::sim::World::new();
                task.reset(&mut w, 2 * seed).unwrap();
                w.observe()
            })
            .collect()
    }

    fn random_clip(cfg: &ClipConfig) -> HashMap<String, Tensor> {
        let store = super::super::ParamStore::clip(3);
        Clip::new(cfg, store.var_builder()).unwrap();
        store.full_state().unwrap().into_iter().collect()
    }

    /// The statistics are pooled exactly: the stem's first BatchNorm (whose input no other
    /// BatchNorm touches) gets the same statistics from one observation at a time as from all
    /// at once; they are those of the observations, not the old ones; only running statistics
    /// change.
    #[test]
    fn calibration_pools_the_statistics_of_the_observations() {
        let cfg = ClipConfig::tiny();
        let state = random_clip(&cfg);
        let obs = observations(4);
        let refs: Vec<&Observation> = obs.iter().collect();
        let (one_by_one, n) = calibrate_on_observations(&cfg, &state, &refs, 2, 1).unwrap();
        let (at_once, _) = calibrate_on_observations(&cfg, &state, &refs, 2, 4).unwrap();
        assert!(n >= 10, "{n} BatchNorms");
        for what in ["visual.bn1.running_mean", "visual.bn1.running_var"] {
            let d = crate::nn::compare::max_rel_diff(&one_by_one[what], &at_once[what]).unwrap();
            assert!(d < 1e-4, "{what}: {d}");
            let moved = crate::nn::compare::max_abs_diff(&at_once[what], &state[what]).unwrap();
            assert!(moved > 1e-3, "{what} unchanged");
        }
        for (k, v) in &state {
            if !k.contains("running_") {
                assert_eq!(
                    crate::nn::compare::max_abs_diff(v, &at_once[k]).unwrap(),
                    0.0,
                    "{k} changed"
                );
            }
        }
        assert!(calibrate_on_observations(&cfg, &state, &[], 2, 4).is_err());
    }
}
