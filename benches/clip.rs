//! CLIP stages: text encoding of one prompt and RN50 prepool on a 320×320 input.
//! `cargo bench --bench clip` (2 threads unless RAYON_NUM_THREADS is set).

use candle_core::{Device, Tensor};
use cliport::clip::ClipTokenizer;
use cliport::diagnostics::clip_bench::{bench_image, formula_rn50, BENCH_PROMPT};
use criterion::{criterion_group, criterion_main, Criterion};

fn clip_benches(c: &mut Criterion) {
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        std::env::set_var("RAYON_NUM_THREADS", "2");
    }
    let clip = formula_rn50().expect("RN50");
    let tok = ClipTokenizer::bundled().expect("tokenizer");
    let ids = tok.encode(BENCH_PROMPT).expect("ids");
    let tokens = Tensor::from_vec(ids, (1, 77), &Device::Cpu).expect("tokens");
    let image = bench_image(320).expect("image");
    let mut g = c.benchmark_group("clip");
    g.sample_size(10);
    g.bench_function("tokenize", |b| {
        b.iter(|| tok.encode(BENCH_PROMPT).expect("ids"))
    });
    g.bench_function("encode_text", |b| {
        b.iter(|| clip.encode_text(&tokens).expect("text"))
    });
    g.bench_function("encode_text_feature", |b| {
        b.iter(|| clip.encode_text_feature(&tokens).expect("feature"))
    });
    g.bench_function("rn50_prepool_320", |b| {
        b.iter(|| clip.prepool(&image).expect("prepool"))
    });
    g.finish();
}

criterion_group!(benches, clip_benches);
criterion_main!(benches);
