//! Training throughput: samples per second of `train_batch` for a network and batch size, and
//! the share of that time spent in matrix products (`cliport bench --stages train`,
//! `benches/train.rs`).

use super::sample::{augment, sample_from, Sample};
use super::trainer::{ClipSource, PickLabel, TrainSettings, Trainer};
use super::{AdamWParams, TrainError};
use crate::data::EpisodeData;
use crate::episode::{run_episode_with, EpisodeOptions, Policy, StepRecord};
use crate::model::ModelConfig;
use crate::nn::kernels::gemm;
use crate::tasks::{make_task_in, Split};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::path::Path;
use std::time::Instant;

/// What one measurement gave.
#[derive(Debug, Clone, serde::Serialize)]
pub struct TrainTiming {
    pub preset: String,
    pub width_mult: f64,
    pub batch: usize,
    /// Timed updates (after one untimed warm-up update).
    pub steps: usize,
    pub trainable_values: usize,
    pub seconds_per_step: f64,
    pub samples_per_second: f64,
    /// Share of the process's CPU time (all threads; wall-clock time where the OS does not
    /// report it) spent inside the matrix products of the convolutions (forward and backward,
    /// CLIP's included).
    pub matmul_share: f64,
    /// Multiply-adds per second inside those products.
    pub matmul_gmacs: f64,
    /// Share of the CPU time in the direct (im2col-free) convolution kernels of the narrow
    /// layers, which do the same multiply-adds without a matrix product.
    pub direct_share: f64,
    /// Multiply-adds per second inside the direct kernels.
    pub direct_gmacs: f64,
    /// Process CPU time over wall time (2 = both of two cores busy).
    pub cpu_per_wall: f64,
    /// Threads per tensor operation (candle's count).
    pub op_threads: usize,
    /// Shards each batch is split into, one thread each ([`Trainer::train_batch`]).
    pub shards: usize,
}

/// `n` augmented training samples of expert episodes (packing-boxes-pairs, train seeds).
pub fn expert_samples(n: usize, n_rotations: usize, seed: u64) -> Result<Vec<Sample>, TrainError> {
    let mut task = make_task_in("packing-boxes-pairs-seen-colors", Split::Train)
        .map_err(|e| TrainError::Data(e.to_string()))?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut out = Vec::with_capacity(n);
    let mut ep_seed = 0u64;
    while out.len() < n {
        let mut steps: Vec<StepRecord> = Vec::new();
        let result = run_episode_with(
            task.as_mut(),
            ep_seed,
            Policy::Oracle,
            &EpisodeOptions::default(),
            &mut |s, _| steps.push(s.clone()),
        )
        .map_err(|e| TrainError::Data(e.to_string()))?;
        ep_seed += 2;
        let ep = EpisodeData::from_run("train", steps, &result);
        for t in 0..ep.steps() {
            if out.len() == n {
                break;
            }
            let mut s = sample_from(&ep, t, n_rotations)?;
            augment(&mut s, &mut rng);
            out.push(s);
        }
    }
    Ok(out)
}

/// A fresh trainer for `model` over a seeded random CLIP (the same operations as a real one).
pub fn bench_trainer(model: ModelConfig, batch: usize) -> Result<Trainer, TrainError> {
    let settings = TrainSettings {
        model,
        optim: AdamWParams::default(),
        seed: 0,
        augment: true,
        clip: ClipSource::Random { seed: 0 },
        pick_label: PickLabel::OneHot,
        batch,
        draw_seed: None,
    };
    Trainer::new(settings, Path::new("."))
}

/// Times `steps` updates of `batch` samples (after a warm-up update).
pub fn measure(model: ModelConfig, batch: usize, steps: usize) -> Result<TrainTiming, TrainError> {
    if batch == 0 || steps == 0 {
        return Err(TrainError::Data(
            "a measurement needs a batch and steps ≥ 1".into(),
        ));
    }
    let samples = expert_samples(batch * (steps + 1), model.n_rotations, 1)?;
    let (preset, width_mult) = (model.name.clone(), model.width_mult);
    let mut trainer = bench_trainer(model, batch)?;
    let trainable_values = trainer.store().trainable_count();
    let mut batches = samples.chunks(batch);
    if let Some(b) = batches.next() {
        trainer.train_batch(b)?;
    }
    let cpu0 = crate::diagnostics::process::process_cpu_time();
    let t = Instant::now();
    gemm::start_counting();
    for b in batches {
        trainer.train_batch(b)?;
    }
    let (mm, direct) = gemm::stop_counting();
    let wall = t.elapsed().as_secs_f64();
    let cpu = crate::diagnostics::process::process_cpu_time()
        .zip(cpu0)
        .map(|(b, a)| (b - a).as_secs_f64());
    Ok(TrainTiming {
        preset,
        width_mult,
        batch,
        steps,
        trainable_values,
        seconds_per_step: wall / steps as f64,
        samples_per_second: (batch * steps) as f64 / wall,
        matmul_share: mm.seconds / cpu.filter(|&c| c > 0.0).unwrap_or(wall),
        matmul_gmacs: mm.macs as f64 / mm.seconds.max(1e-12) * 1e-9,
        direct_share: direct.seconds / cpu.filter(|&c| c > 0.0).unwrap_or(wall),
        direct_gmacs: direct.macs as f64 / direct.seconds.max(1e-12) * 1e-9,
        cpu_per_wall: cpu.map_or(f64::NAN, |c| c / wall),
        op_threads: candle_core::utils::get_num_threads(),
        shards: crate::threads::kernel_threads().min(batch),
    })
}
