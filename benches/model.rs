//! Model speed: `cargo bench --bench model`.
//!
//! Criterion times the attention and transport forwards of the `tiny` preset (cheap enough
//! for a busy machine), and our convolution fast paths against candle's `conv2d` on shapes of
//! the model's streams. With `CLIPORT_BENCH_FULL=1` it first runs one full act() of the
//! `cliport` preset on formula weights and prints the per-stage wall and CPU times and the
//! peak RSS, then criterion times that full-size act() (group `cliport_full`, 10 samples:
//! a few minutes). The side-by-side comparison with the original is in the README. With
//! `CLIPORT_BENCH_WINOGRAD=1` it prints instead the per-shape table of im2col against each
//! Winograd tile that `nn::plan`'s thresholds come from.

use candle_core::Module;
use candle_core::{Device, Tensor};
use cliport::diagnostics::process::{peak_rss_bytes, process_cpu_time, rss_bytes};
use cliport::diagnostics::profile_decide;
use cliport::model::{Cliport, ModelConfig};
use cliport::nn::layers::conv::Conv2d;
use cliport::vocab::Pixel;
use criterion::Criterion;

fn fixture_image() -> Vec<f32> {
    let p = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/parity/attention.safetensors");
    let t = candle_core::safetensors::load(&p, &Device::Cpu).expect("parity fixture");
    t["image"].flatten_all().unwrap().to_vec1::<f32>().unwrap()
}

fn tokens() -> Tensor {
    let ids = cliport::clip::ClipTokenizer::bundled()
        .unwrap()
        .encode("pack all the blue and yellow blocks into the brown box")
        .unwrap();
    Tensor::from_vec(ids, (1, 77), &Device::Cpu).unwrap()
}

fn gib(b: Option<u64>) -> f64 {
    b.unwrap_or(0) as f64 / (1u64 << 30) as f64
}

fn full_act() {
    let t = std::time::Instant::now();
    let m = Cliport::formula(&ModelConfig::cliport()).expect("formula model");
    println!(
        "cliport formula model: built in {:.1?}, RSS {:.2} GiB",
        t.elapsed(),
        gib(rss_bytes())
    );
    let hwc = fixture_image();
    let cpu0 = process_cpu_time();
    let t = std::time::Instant::now();
    let l = m.encode(&tokens()).expect("encode");
    let encode_text = t.elapsed();
    let img = m.image_tensor(&hwc).expect("image");
    let (d, s) = profile_decide(&m, &img, &l, encode_text).expect("act");
    let cpu = process_cpu_time()
        .zip(cpu0)
        .map(|(b, a)| b - a)
        .unwrap_or_default();
    println!(
        "act(): pick {:?} place {:?} rot {}",
        d.pick, d.place, d.rot.k
    );
    println!(
        "stages (wall): encode_text {:.2?}, attention {:.2?}, pick_softmax {:.2?}, crops {:.2?}, query {:.2?}, key {:.2?}, correlation {:.2?}, place_softmax {:.2?}",
        s.encode_text, s.attention, s.pick_softmax, s.crops, s.query, s.key, s.correlation, s.place_softmax
    );
    println!(
        "act() total: wall {:.2?}, CPU {:.2?}; peak RSS (VmHWM) {:.2} GiB",
        s.total,
        cpu,
        gib(peak_rss_bytes())
    );
}

/// The full-size act() (formula weights, the parity scene's image), timed by criterion.
fn full_act_group(c: &mut Criterion) {
    let m = Cliport::formula(&ModelConfig::cliport()).expect("formula model");
    let hwc = fixture_image();
    let tokens = tokens();
    let mut g = c.benchmark_group("cliport_full");
    g.sample_size(10)
        .measurement_time(std::time::Duration::from_secs(120));
    g.bench_function("act", |b| {
        b.iter(|| {
            let l = m.encode(&tokens).expect("encode");
            m.decide(&m.image_tensor(&hwc).expect("image"), &l)
                .expect("act")
        })
    });
    g.finish();
}

/// 3×3 stride-1 layers of the full-size act() (batch, in, out, height, width): the streams'
/// first layers on the padded image and on the 36 query crops, the LingUNet decoder's, the
/// ResNet45's and CLIP's deep layers.
const ACT_3X3: [(usize, usize, usize, usize, usize); 12] = [
    (1, 64, 64, 320, 320),
    (36, 64, 64, 64, 64),
    (1, 128, 128, 160, 160),
    (1, 512, 256, 80, 80),
    (36, 512, 256, 16, 16),
    (1, 1024, 512, 40, 40),
    (36, 1024, 512, 8, 8),
    (1, 2048, 1024, 20, 20),
    (36, 2048, 1024, 4, 4),
    (36, 512, 512, 8, 8),
    (36, 1024, 1024, 4, 4),
    (1, 256, 256, 96, 56),
];

/// With `CLIPORT_BENCH_WINOGRAD=1`: every shape of [`ACT_3X3`] by im2col and by each Winograd
/// tile, alternating, best of three, as a table (what [`cliport::nn::plan`]'s thresholds are
/// read from).
fn winograd_table() {
    use cliport::nn::plan::{with_winograd, WinogradChoice};
    let choices = [
        ("im2col", WinogradChoice::Off),
        ("F(2,3)", WinogradChoice::Tile(2)),
        ("F(4,3)", WinogradChoice::Tile(4)),
        ("F(6,3)", WinogradChoice::Tile(6)),
    ];
    println!("shape (b, c, o, h, w) | GMAC | ms: im2col F(2,3) F(4,3) F(6,3) | planned");
    for &(b, ci, co, h, w) in &ACT_3X3 {
        let ramp = |n: usize, k: usize| (0..n).map(move |i| ((i * k) % 1000) as f32 / 1000.0 - 0.5);
        let x = Tensor::from_iter(ramp(b * ci * h * w, 7919), &Device::Cpu)
            .and_then(|t| t.reshape((b, ci, h, w)))
            .unwrap();
        let wt = Tensor::from_iter(ramp(co * ci * 9, 104729).map(|v| v * 0.05), &Device::Cpu)
            .and_then(|t| t.reshape((co, ci, 3, 3)))
            .unwrap();
        let conv = Conv2d::new(wt, None, 1, 1).unwrap();
        let mut best = [f64::INFINITY; 4];
        for _ in 0..3 {
            for (i, &(_, choice)) in choices.iter().enumerate() {
                let t = std::time::Instant::now();
                with_winograd(choice, || conv.forward(&x).unwrap());
                best[i] = best[i].min(t.elapsed().as_secs_f64() * 1e3);
            }
        }
        let shape = cliport::nn::plan::ConvShape {
            b,
            c: ci,
            h,
            w,
            o: co,
            k: 3,
            s: 1,
            p: 1,
        };
        let planned = cliport::nn::plan::conv_algorithm(
            shape,
            cliport::threads::kernel_threads(),
            cliport::nn::plan::Mode::Inference,
        );
        println!(
            "({b}, {ci}, {co}, {h}, {w}) | {:.2} | {:.1} {:.1} {:.1} {:.1} | {planned:?}",
            shape.macs() as f64 * 1e-9,
            best[0],
            best[1],
            best[2],
            best[3]
        );
    }
}

fn main() {
    // The process settings the `cliport` binary runs with (cli/mod.rs): freed memory reused,
    // candle's element-wise ops on the calling thread; before any tensor work or thread.
    cliport::allocator::keep_freed_memory();
    cliport::threads::inline_elementwise_ops();
    if std::env::var_os("CLIPORT_BENCH_WINOGRAD").is_some() {
        winograd_table();
        return;
    }
    let full = std::env::var_os("CLIPORT_BENCH_FULL").is_some();
    if full {
        full_act();
    }
    let mut c = Criterion::default().configure_from_args().sample_size(10);
    if full {
        full_act_group(&mut c);
    }
    let m = Cliport::formula(&ModelConfig::tiny()).expect("tiny model");
    let hwc = fixture_image();
    let img = m.image_tensor(&hwc).unwrap();
    let l = m.encode(&tokens()).unwrap();
    let bn = m.config().bn_mode;
    c.bench_function("tiny/attention_forward", |b| {
        b.iter(|| m.attention.forward(&img, &l.attention, bn).unwrap())
    });
    c.bench_function("tiny/transport_forward", |b| {
        b.iter(|| {
            m.transport
                .forward(&img, Pixel::new(288, 68), &l.key, &l.query, bn)
                .unwrap()
        })
    });
    // (batch, in, out, side, kernel): a full-width 3×3 and 1×1 on the 320² padded input, the
    // 36 rotated 64² crops of the query stream, a deep low-resolution 3×3.
    for &(b, ci, co, side, k) in &[
        (1, 64, 64, 320, 3),
        (1, 64, 64, 320, 1),
        (36, 64, 64, 64, 3),
        (1, 256, 256, 80, 3),
    ] {
        let x = Tensor::ones((b, ci, side, side), candle_core::DType::F32, &Device::Cpu).unwrap();
        let w = Tensor::ones((co, ci, k, k), candle_core::DType::F32, &Device::Cpu).unwrap();
        let conv = Conv2d::new(w.clone(), None, 1, k / 2).unwrap();
        let name = format!("conv/b{b}_{ci}to{co}_{side}px_k{k}");
        c.bench_function(&format!("{name}/ours"), |bch| {
            bch.iter(|| conv.forward(&x).unwrap())
        });
        c.bench_function(&format!("{name}/candle"), |bch| {
            bch.iter(|| x.conv2d(&w, k / 2, 1, 1, 1).unwrap())
        });
    }
    correlations(&mut c);
    c.final_summary();
}

/// The transport's FFT correlation: a `fast` training sample's (float32, forward and
/// backward) and a full-size act()'s (float64, forward).
fn correlations(c: &mut Criterion) {
    use cliport::nn::ops::correlation::{correlate_fft, correlate_fft32};
    let dev = Device::Cpu;
    let ramp = |n: usize| (0..n).map(|i| ((i * 7919) % 1000) as f32 / 1000.0 - 0.5);
    let var = |dims: &[usize]| {
        let n = dims.iter().product();
        candle_core::Var::from_vec(ramp(n).collect(), dims, &dev).unwrap()
    };
    let (key, kernel) = (var(&[1, 3, 192, 112]), var(&[12, 3, 32, 32]));
    c.bench_function("correlation/fast_train_f32_forward_backward", |b| {
        b.iter(|| {
            let out = correlate_fft32(key.as_tensor(), kernel.as_tensor(), 16).unwrap();
            out.sum_all().unwrap().backward().unwrap()
        })
    });
    let key = Tensor::from_iter(ramp(3 * 384 * 224), &dev)
        .and_then(|t| t.reshape((1, 3, 384, 224)))
        .unwrap();
    let kernel = Tensor::from_iter(ramp(36 * 3 * 64 * 64), &dev)
        .and_then(|t| t.reshape((36, 3, 64, 64)))
        .unwrap();
    c.bench_function("correlation/cliport_act_f64_forward", |b| {
        b.iter(|| correlate_fft(&key, &kernel, 32).unwrap())
    });
}
