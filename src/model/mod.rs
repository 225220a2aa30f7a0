//! The CLIPort two-stream transporter (spec `model.md`): spatial stream, CLIP-LingUNet
//! semantic stream, their fusions, the attention (pick) and transport (place) modules, the
//! rotation warp, and the presets (the correlation is `nn::ops::correlation`).

pub mod attention;
pub mod blocks;
pub mod config;
pub mod fusion;
pub mod input_grid;
pub mod keys;
pub mod lingunet;
pub mod load;
pub mod meter;
pub mod preprocess;
pub mod semantic;
pub mod spatial;
pub mod transport;
pub mod two_stream;

pub use crate::nn::layers::norm::BnMode;
pub use attention::Attention;
pub use config::ModelConfig;
pub use load::{load_cliport, load_cliport_on, stated_config, LoadError, LoadReport};
pub use meter::{Meter, Readings, Unmetered};
pub use transport::{Transport, TransportFeatures};
pub use two_stream::{Cliport, Decision, EncodedInstruction};
