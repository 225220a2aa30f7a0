//! Where parameters come from: formula weights (parity fixtures), and — to come — safetensors,
//! original torch-zip checkpoints, and checks of keys and shapes against a model.

mod formula;

pub use formula::{fnv1a64, formula_tensor, formula_value, FormulaBackend};
