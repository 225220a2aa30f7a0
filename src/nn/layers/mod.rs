//! The layers the models hold: a convolution and a BatchNorm, each choosing at every call
//! between the inference kernels and the training op.

pub mod conv;
pub mod norm;
