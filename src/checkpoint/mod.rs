//! Where parameters come from: formula weights (parity fixtures), and — to come — safetensors,
//! original torch-zip checkpoints, and checks of keys and shapes against a model.

mod formula;

pub use formula::{formula_tensor, formula_value, fnv1a64, FormulaBackend};
