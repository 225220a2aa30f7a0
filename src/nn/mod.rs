//! The layers the CLIP encoders and the CLIPort streams share, in three tiers, with one choice
//! of convolution algorithm:
//! - [`layers`]: `Conv2d` and `BatchNorm`, what the models hold and call;
//! - [`ops`]: the differentiable operations with their own CPU forward and backward
//!   (convolution, BatchNorm, stream fusion, resampling, the rotation warp, the transport's FFT
//!   correlation) and the switch that turns them off for op-by-op reference runs;
//! - [`kernels`]: raw CPU loops on slices (GEMM, im2col, the direct AVX2 / AVX-512 kernels, the
//!   stacked shifted products, Winograd, per-thread scratch);
//! - [`plan`]: which kernel a convolution runs on, for inference and for training.
//!
//! Below `clip` and `model`; it imports only the floor (`checkpoint`'s formula values,
//! `threads`).

pub mod kernels;
pub mod layers;
pub mod ops;
pub mod plan;

pub use ops::switch::with_op_by_op;

#[cfg(any(test, feature = "diagnostics"))]
pub mod compare;
#[cfg(feature = "diagnostics")]
pub mod work;
