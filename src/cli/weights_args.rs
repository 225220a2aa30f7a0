//! `--weights DIR | --checkpoint FILE`: where the learned agent's weights come from, for every
//! command that runs it.

use cliport::eval::{resolve_weights, AgentSpec};
use std::path::PathBuf;

#[derive(clap::Args, Debug, Clone)]
pub struct WeightsArgs {
    /// Weights folder of the learned agent: a bundle holding model.safetensors, or a folder
    /// with exactly one .safetensors/.ckpt file (default: the shipped bundle in
    /// weights/tabletop-fast, or $CLIPORT_WEIGHTS).
    #[arg(long, value_name = "DIR", conflicts_with = "checkpoint")]
    pub weights: Option<PathBuf>,
    /// Weight file of the learned agent: an original .ckpt or our .safetensors; the model
    /// preset is recognised from the tensors.
    #[arg(long, value_name = "FILE")]
    pub checkpoint: Option<PathBuf>,
}

impl WeightsArgs {
    /// Whether either flag was given.
    pub fn given(&self) -> bool {
        self.weights.is_some() || self.checkpoint.is_some()
    }

    /// The learned agent these flags name.
    pub fn spec(&self) -> AgentSpec {
        AgentSpec::Cliport {
            weights: self.weights.clone(),
            checkpoint: self.checkpoint.clone(),
        }
    }

    /// The weight file these flags name (the shipped bundle's when neither is given).
    pub fn resolve(&self) -> anyhow::Result<PathBuf> {
        Ok(resolve_weights(
            self.weights.as_deref(),
            self.checkpoint.as_deref(),
        )?)
    }
}
