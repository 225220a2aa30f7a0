//! Differentiable operations with their own CPU forward and backward, in place of candle's
//! op-by-op graphs: convolution (with bias, ReLU, residual and frozen-skip variants), BatchNorm,
//! the lateral and stream fusions, bilinear resampling, the rotation warp and the transport's
//! FFT correlation; and [`switch`], which turns the fused ones off on a thread.

pub mod conv;
pub mod correlation;
pub mod fusion;
pub mod norm;
pub mod resample;
pub mod switch;
pub mod warp;
