//! Task-level stages of the episode loop: scene reset, the expert's choice, one expert
//! pick-and-place step, a whole expert episode (`cargo bench --bench tasks`).

use cliport::episode::apply_action;
use cliport::episode::{run_episode, EpisodeOptions, Policy};
use cliport::render::WorldView;
use cliport::sim::World;
use cliport::tasks::{make_task_in, task_names, Split};
use criterion::{criterion_group, criterion_main, Criterion};

fn bench_tasks(c: &mut Criterion) {
    for name in task_names() {
        let mut g = c.benchmark_group(name.as_str());
        g.sample_size(10);
        let mut task = make_task_in(&name, Split::Test).unwrap();
        let mut world = World::new();
        let mut seed = 10001;
        g.bench_function("reset", |b| {
            b.iter(|| {
                task.reset(&mut world, seed).unwrap();
                seed += 2;
            })
        });
        task.reset(&mut world, 10001).unwrap();
        g.bench_function("render", |b| b.iter(|| world.observe()));
        g.bench_function("oracle_action", |b| b.iter(|| task.oracle(&world)));
        g.bench_function("reset_and_one_step", |b| {
            b.iter(|| {
                task.reset(&mut world, 10001).unwrap();
                match task.oracle(&world) {
                    Some(a) => apply_action(task.as_mut(), &mut world, &a).total_reward,
                    None => task.reward(),
                }
            })
        });
        let mut seed = 10001;
        g.bench_function("oracle_episode", |b| {
            b.iter(|| {
                let r = run_episode(
                    task.as_mut(),
                    seed,
                    Policy::Oracle,
                    &EpisodeOptions::default(),
                )
                .unwrap();
                seed += 2;
                r.total_reward
            })
        });
        g.finish();
    }
}

criterion_group!(benches, bench_tasks);
criterion_main!(benches);
