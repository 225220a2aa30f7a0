//! Where parameters come from: formula weights (parity fixtures), safetensors files, original
//! torch-zip checkpoints (`.ckpt`/`.pth`), and checks of keys and shapes against a model.

mod error;
mod formula;

<<<<<<< HEAD
=======
pub use error::{CheckpointError, WrongShape};
>>>>>>> clip
pub use formula::{fnv1a64, formula_tensor, formula_value, FormulaBackend};
