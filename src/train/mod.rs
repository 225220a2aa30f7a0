//! Training: fine-tuning the CLIPort streams on oracle demonstrations (`cliport train`) and the
//! contrastive pretraining of a small "tabletop CLIP" (`cliport pretrain-clip`).
//!
//! * [`params`] serves the model code its tensors (trainable `Var`s, frozen CLIP constants);
//! * [`sample`] draws seeded, augmented training records; [`loss`] the one-hot cross-entropy;
//! * [`adamw`] the optimiser with saveable state; [`trainer`] one step, checkpoints, resume;
//! * [`validate`] mean reward of the oracle-free agent on val-split episodes;
//! * [`contrastive`] / [`clip_data`] the CLIP pretraining (symmetric InfoNCE on renders).

pub mod adamw;
pub mod clip_calibration;
pub mod clip_data;
pub mod clip_slots;
pub mod contrastive;
mod error;
pub mod export;
pub mod init;
pub mod loss;
pub mod memory;
pub mod params;
pub mod prefetch;
pub mod sample;
pub mod throughput;
pub mod trainer;
pub mod validate;

pub use adamw::{AdamW, AdamWParams};
pub use error::TrainError;
pub use params::{FrozenClip, ParamStore};
pub use prefetch::{DrawPlan, Prefetcher};
pub use sample::{DemoPool, Sample, DEFAULT_CACHE_BYTES};
pub use trainer::{
    is_checkpoint_folder, load_checkpoint_model, ClipSource, PickLabel, StepStats, TrainSettings,
    Trainer, CHECKPOINT_MODEL, CHECKPOINT_OPTIMIZER, CHECKPOINT_STATE,
};
pub use validate::{validate, ValReport};
