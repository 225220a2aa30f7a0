//! One training update of the `fast` network (batch 1 and 8) and of the same network at 4× its
//! width, on expert samples over a random CLIP: `cargo bench --bench train`.

use cliport::model::ModelConfig;
use cliport::train::throughput::{bench_trainer, expert_samples};
use criterion::{criterion_group, criterion_main, Criterion};

fn updates(c: &mut Criterion) {
    cliport::allocator::keep_freed_memory();
    cliport::threads::inline_elementwise_ops();
    cliport::threads::fix_op_threads(None);
    let mut group = c.benchmark_group("train_update");
    group.sample_size(10);
    let wide = ModelConfig {
        width_mult: 0.25,
        ..ModelConfig::fast()
    };
    for (name, model, batch) in [
        ("fast_b1", ModelConfig::fast(), 1),
        ("fast_b8", ModelConfig::fast(), 8),
        ("fast_w4x_b1", wide, 1),
    ] {
        let samples = expert_samples(batch, model.n_rotations, 1).expect("expert samples");
        let mut trainer = bench_trainer(model, batch).expect("a trainer");
        group.bench_function(name, |b| {
            b.iter(|| trainer.train_batch(&samples).expect("an update"))
        });
    }
    group.finish();
}

criterion_group!(benches, updates);
criterion_main!(benches);
