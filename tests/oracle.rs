//! The scripted expert solves every task (spec §8, Appendix D), and episodes are reproducible.
//!
//! `ORACLE_EPISODES=200 cargo test --release --test oracle -- --ignored --nocapture` runs the
//! full measurement (200 test-split episodes per task) and prints mean reward / success / time.

use cliport::episode::{run_episode, EpisodeOptions, Policy};
use cliport::tasks::{make_task_in, split_seeds, task_names, Split};
use std::time::Instant;

fn oracle_stats(task: &str, split: Split, n: usize) -> (f64, f64, f64, Vec<(u64, f64)>) {
    let mut t = make_task_in(task, split).unwrap();
    let (mut sum, mut ok, mut fails) = (0.0, 0usize, Vec::new());
    let start = Instant::now();
    for seed in split_seeds(split, n, None) {
        let r = run_episode(t.as_mut(), seed, Policy::Oracle, &EpisodeOptions::default()).unwrap();
        sum += r.total_reward;
        if r.success {
            ok += 1;
        } else {
            fails.push((seed, r.total_reward));
        }
    }
    let secs = start.elapsed().as_secs_f64() / n as f64;
    (sum / n as f64, ok as f64 / n as f64, secs, fails)
}

#[test]
fn oracle_solves_a_handful_of_seeds_per_task() {
    for task in task_names() {
        for split in [Split::Train, Split::Test] {
            let (mean, success, _, fails) = oracle_stats(&task, split, 4);
            // Allow one failure in four: physics may occasionally spoil a placement.
            assert!(
                success >= 0.75 && mean >= 0.75,
                "{task} {split}: mean {mean:.3} success {success:.2} failures {fails:?}"
            );
        }
    }
}

#[test]
#[ignore = "long: the full oracle measurement"]
fn oracle_measurement() {
    let n: usize = std::env::var("ORACLE_EPISODES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(200);
    let only = std::env::var("ORACLE_TASK").ok();
    for task in task_names() {
        if only.as_ref().is_some_and(|o| !task.contains(o.as_str())) {
            continue;
        }
        let (mean, success, secs, fails) = oracle_stats(&task, Split::Test, n);
        println!(
            "{task:36} episodes {n:4}  mean reward {mean:.4}  success {:.1}%  {:.3} s/episode  failures {fails:?}",
            success * 100.0,
            secs
        );
    }
}
