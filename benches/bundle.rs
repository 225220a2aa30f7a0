//! The shipped bundle's act() latency, the product's ≤ 100 ms goal: `cargo bench --bench bundle`.
//!
//! One act() of `weights/tabletop-fast` on the first test scene of packing-boxes-pairs, with the
//! instruction encoded once before timing, as within an episode. It runs at the threads per
//! operation the commands give this bundle (`ModelConfig::preferred_op_threads`: 1) unless
//! `RAYON_NUM_THREADS` says otherwise, so it times what `cliport run` does.

use cliport::eval::{build_agent, preferred_op_threads, AgentSpec, DEFAULT_BUNDLE};
use cliport::render::WorldView;
use criterion::Criterion;

fn main() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("weights")
        .join(DEFAULT_BUNDLE);
    let spec = AgentSpec::Cliport {
        weights: Some(dir),
        checkpoint: None,
    };
    // As the CLI does, before any tensor work (nothing else runs yet).
    if std::env::var_os("RAYON_NUM_THREADS").is_none() {
        if let Some(n) = preferred_op_threads(&spec) {
            std::env::set_var("RAYON_NUM_THREADS", n.to_string());
        }
    }
    let mut agent = build_agent(&spec)
        .expect("the shipped bundle loads")
        .expect("a learned agent");
    let name = "packing-boxes-pairs-seen-colors";
    let mut task = cliport::tasks::make_task_in(name, cliport::tasks::Split::Test).unwrap();
    let mut world = cliport::sim::World::new();
    task.reset(&mut world, cliport::tasks::FIRST_TEST_SEED)
        .unwrap();
    let obs = world.observe();
    let instruction = task.instruction();
    agent.act(&obs, &instruction).unwrap();
    let mut c = Criterion::default().configure_from_args().sample_size(10);
    c.bench_function("bundle/act", |b| {
        b.iter(|| agent.act(&obs, &instruction).unwrap())
    });
    c.final_summary();
}
