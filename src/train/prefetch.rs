//! Sample preparation ahead of the update: a thread draws, decodes and augments the batches of
//! the next steps while the current one trains.

use super::sample::{DemoPool, Sample};
use super::TrainError;
use std::sync::mpsc::{sync_channel, Receiver};
use std::sync::Arc;
use std::thread::JoinHandle;

/// What fixes the samples a run draws.
#[derive(Debug, Clone, Copy)]
pub struct DrawPlan {
    pub seed: u64,
    /// Index of the first sample to draw (samples the run has already trained on).
    pub first: u64,
    /// Samples per batch.
    pub batch: usize,
    pub n_rotations: usize,
    pub augment: bool,
}

impl DrawPlan {
    /// The draws that continue `trainer`'s run: its sample seed (a fine-tune's own, see
    /// [`super::TrainSettings::draw_seed`]), from the first sample it has not trained on.
    pub fn continuing(trainer: &super::Trainer) -> Self {
        let s = trainer.settings();
        Self {
            seed: s.sample_seed(),
            first: trainer.samples(),
            batch: s.batch,
            n_rotations: s.model.n_rotations,
            augment: s.augment,
        }
    }
}

/// Batches in order, prepared by a background thread at most `depth` batches ahead.
pub struct Prefetcher {
    rx: Option<Receiver<Result<Vec<Sample>, TrainError>>>,
    handle: Option<JoinHandle<()>>,
}

impl Prefetcher {
    pub fn start(pool: Arc<DemoPool>, plan: DrawPlan, depth: usize) -> Self {
        let (tx, rx) = sync_channel(depth.max(1));
        let handle = std::thread::Builder::new()
            .name("cliport-prefetch".into())
            .spawn(move || {
                let mut next = plan.first;
                loop {
                    let batch: Result<Vec<Sample>, TrainError> = (0..plan.batch as u64)
                        .map(|j| pool.draw(plan.seed, next + j, plan.n_rotations, plan.augment))
                        .collect();
                    next += plan.batch as u64;
                    let failed = batch.is_err();
                    // The receiver is gone: the run ended.
                    if tx.send(batch).is_err() || failed {
                        return;
                    }
                }
            })
            .ok();
        let rx = handle.as_ref().map(|_| rx);
        Self { rx, handle }
    }

    /// The next batch.
    pub fn next_batch(&mut self) -> Result<Vec<Sample>, TrainError> {
        match self.rx.as_ref().map(|rx| rx.recv()) {
            Some(Ok(batch)) => batch,
            _ => Err(TrainError::Data(
                "the sample preparation thread stopped".into(),
            )),
        }
    }
}

impl Drop for Prefetcher {
    fn drop(&mut self) {
        // Dropping the receiver ends the thread at its next send.
        self.rx.take();
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}
