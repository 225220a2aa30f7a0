//! Timings of the CLIP stages for `cliport bench` (the criterion bench `benches/clip.rs` times
//! the same calls): RN50 on formula weights, one prompt, one 320×320 image.

use crate::checkpoint::FormulaBackend;
use crate::clip::{Clip, ClipConfig, ClipError, ClipTokenizer};
use candle_core::{DType, Device, Tensor};
use candle_nn::VarBuilder;
use std::time::{Duration, Instant};

/// The prompt the CLIP benches encode.
pub const BENCH_PROMPT: &str = "pack all the blue and yellow blocks into the brown box";

/// Median wall time of each CLIP stage.
#[derive(Clone, Debug)]
pub struct ClipTimings {
    /// Building RN50 from formula weights (not part of inference).
    pub build: Duration,
    /// Tokenizing one prompt.
    pub tokenize: Duration,
    /// `encode_text` of one prompt ([1, 77]).
    pub encode_text: Duration,
    /// `encode_text_feature` of one prompt (sentence feature only).
    pub encode_text_feature: Duration,
    /// `prepool` of one [1, 3, 320, 320] image.
    pub prepool_320: Duration,
    /// Runs each median is taken over.
    pub runs: usize,
}

/// RN50 with the parity formula weights under the attention stream's CLIP prefix.
pub fn formula_rn50() -> Result<Clip, ClipError> {
    let vb = VarBuilder::from_backend(Box::new(FormulaBackend::new()), DType::F32, Device::Cpu);
    Ok(Clip::new(
        &ClipConfig::rn50(),
        vb.pp(crate::clip::DEFAULT_CKPT_PREFIX),
    )?)
}

/// A deterministic CLIP-normalised-looking [1, 3, size, size] input.
pub fn bench_image(size: usize) -> Result<Tensor, ClipError> {
    let n = 3 * size * size;
    let t = Tensor::arange(0u32, n as u32, &Device::Cpu)?
        .to_dtype(DType::F32)?
        .affine(0.0137, 0.0)?
        .sin()?
        .reshape((1, 3, size, size))?;
    Ok(t)
}

fn median(mut v: Vec<Duration>) -> Duration {
    v.sort();
    v[v.len() / 2]
}

/// Time the stages, `runs` times each (at least 1), after one warm-up call.
pub fn clip_timings(runs: usize) -> Result<ClipTimings, ClipError> {
    let runs = runs.max(1);
    let t0 = Instant::now();
    let clip = formula_rn50()?;
    let build = t0.elapsed();
    let tok = ClipTokenizer::bundled()?;
    let image = bench_image(320)?;
    let ids = tok.encode(BENCH_PROMPT)?;
    let tokens = Tensor::from_vec(ids, (1, 77), &Device::Cpu)?;
    clip.encode_text(&tokens)?;
    clip.prepool(&image)?;
    let mut tk = Vec::new();
    let mut te = Vec::new();
    let mut tf = Vec::new();
    let mut tp = Vec::new();
    for _ in 0..runs {
        let t = Instant::now();
        tok.encode(BENCH_PROMPT)?;
        tk.push(t.elapsed());
        let t = Instant::now();
        clip.encode_text(&tokens)?;
        te.push(t.elapsed());
        let t = Instant::now();
        clip.encode_text_feature(&tokens)?;
        tf.push(t.elapsed());
        let t = Instant::now();
        clip.prepool(&image)?;
        tp.push(t.elapsed());
    }
    Ok(ClipTimings {
        build,
        tokenize: median(tk),
        encode_text: median(te),
        encode_text_feature: median(tf),
        prepool_320: median(tp),
        runs,
    })
}
