//! Fusing RGB-D captures into the observation (`cargo bench --bench fusion`): the three D415
//! frames of the fixture capture (640×480 each), decoded already, and the whole capture folder
//! read from disk (PNG decoding included).

use cliport::cameras::Capture;
use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;
use std::path::Path;

fn bench_fusion(c: &mut Criterion) {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/cameras/packing-boxes-pairs-seed0");
    let capture = Capture::read(&dir).unwrap();
    let mut g = c.benchmark_group("fusion");
    g.sample_size(30);
    g.bench_function("fuse_3x640x480", |b| {
        b.iter(|| black_box(capture.fuse().unwrap()))
    });
    g.bench_function("read_and_fuse_folder", |b| {
        b.iter(|| black_box(Capture::read(&dir).unwrap().observation().unwrap()))
    });
    g.finish();
}

criterion_group!(benches, bench_fusion);
criterion_main!(benches);
