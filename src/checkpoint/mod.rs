//! Where parameters come from: formula weights (parity fixtures), safetensors files, original
//! torch-zip checkpoints (`.ckpt`/`.pth`), and checks of keys and shapes against a model.
//!
//! Everything reads into a [`StateDict`] (named tensors in file order), which upcasts
//! ([`StateDict::upcast_f32`]), selects a prefix ([`StateDict::with_prefix`]), checks keys and
//! shapes ([`StateDict::check`], one error listing every problem) and becomes a `VarBuilder`
//! ([`StateDict::into_var_builder`]).

mod canonical;
mod error;
mod formula;
pub mod pickle;
mod read;
mod safetensors_file;
pub mod safetensors_rules;
mod state_dict;
mod torch_zip;

pub use canonical::canonical_safetensors;
pub use error::{CheckpointError, WrongShape};
pub use formula::{fnv1a64, fnv1a64_bytes, formula_tensor, formula_value, FormulaBackend};
pub use read::{read_raw, read_weights};
pub use safetensors_file::{
    read_safetensors, read_safetensors_from, read_safetensors_metadata, write_safetensors,
};
pub use state_dict::StateDict;
pub use torch_zip::{read_torch_zip, read_torch_zip_from};
