//! The layers the CLIP encoders and the CLIPort streams share: convolution (with its CPU
//! fast paths: im2col, GEMM, direct kernels, shifted products, fused residual, per-thread
//! scratch), BatchNorm, resampling and the rotation warp. Below `clip` and `model`; it
//! imports only the floor (`checkpoint`'s formula values, `threads`).

pub mod conv;
pub mod conv_op;
pub mod cpu_data;
pub mod direct_conv;
pub mod fusion_op;
pub mod gemm;
pub mod im2col;
pub mod norm;
pub mod norm_op;
pub mod resample;
pub mod scratch;
pub mod shifted_gemm;
pub mod training_ops;
pub mod warp;

pub use training_ops::with_op_by_op;

#[cfg(any(test, feature = "diagnostics"))]
pub mod compare;
#[cfg(feature = "diagnostics")]
pub mod work;
