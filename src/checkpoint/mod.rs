//! Where parameters come from: formula weights (parity fixtures), safetensors files, original
//! torch-zip checkpoints (`.ckpt`/`.pth`), and checks of keys and shapes against a model.

mod error;
mod formula;

pub use error::{CheckpointError, WrongShape};
pub use formula::{fnv1a64, formula_tensor, formula_value, FormulaBackend};
