//! Loading CLIP and checkpoints: original torch-zip checkpoints (both zip layouts), safetensors,
//! local CLIP directories, the hub cache layout, and the errors for broken files.
//! `cargo test --release --test clip_loading`

mod checkpoint;
mod cli;
mod source;
mod torch_writer;
