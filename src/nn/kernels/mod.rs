//! Raw CPU loops on f32 slices, below the layers and ops: the one matrix product ([`gemm`]),
//! column matrices ([`im2col`]), the register-blocked direct kernels of narrow layers
//! ([`direct`], AVX2 and AVX-512), the stacked shifted products of 3×3 training layers
//! ([`shifted`]), Winograd's minimal filtering ([`winograd`]), and the memory they run in
//! ([`scratch`], [`cpu_data`]). Which of them serves a convolution is [`super::plan`]'s choice.

pub mod cpu_data;
pub mod direct;
pub mod gemm;
pub mod im2col;
pub mod scratch;
pub mod shifted;
pub mod winograd;
