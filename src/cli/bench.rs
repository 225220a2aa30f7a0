//! `cliport bench`: wall-clock timings of the stages of the episode loop, per task.

use clap::Args;
use cliport::episode::{run_episode, EpisodeOptions, Policy};
use cliport::sim::World;
use cliport::tasks::{make_task_in, split_seeds, task_names, Split};
use indicatif::ProgressBar;
use serde::Serialize;
use std::time::Instant;

#[derive(Args, Debug)]
pub struct BenchArgs {
    /// Print the timings as JSON instead of a table.
    #[arg(long)]
    json: bool,
    /// Episodes (test seeds 10001, 10003, …) timed per task.
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..))]
    episodes: u64,
    /// Only tasks whose name contains this text.
    #[arg(long)]
    task: Option<String>,
}

/// Mean wall-clock milliseconds of each stage for one task.
#[derive(Serialize)]
struct TaskTiming {
    task: String,
    episodes: usize,
    /// `Task::reset`: scene generation + settling.
    reset_ms: f64,
    /// `World::observe`: one 320×160 colour + height render.
    render_ms: f64,
    /// The scripted expert choosing one action (segmentation + render + pose algebra).
    oracle_ms: f64,
    /// `World::pick_place` of the expert's first action, settle included.
    pick_place_ms: f64,
    /// A whole expert episode (`run_episode`, reset included).
    episode_ms: f64,
    mean_reward: f64,
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

pub fn main(args: BenchArgs) -> anyhow::Result<()> {
    let names: Vec<String> = task_names()
        .into_iter()
        .filter(|n| args.task.as_ref().is_none_or(|t| n.contains(t.as_str())))
        .collect();
    if names.is_empty() {
        anyhow::bail!(
            "no task name contains `{}`; tasks are: {}",
            args.task.unwrap_or_default(),
            task_names().join(", ")
        );
    }
    let n = args.episodes as usize;
    let bar = ProgressBar::new((names.len() * n) as u64);
    let mut rows = Vec::new();
    for name in &names {
        let mut task = make_task_in(name, Split::Test)?;
        let (mut reset, mut render, mut oracle, mut pp, mut episode, mut reward) =
            (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        for seed in split_seeds(Split::Test, n, None) {
            let mut world = World::new();
            let t = Instant::now();
            task.reset(&mut world, seed)?;
            reset += ms(t);
            let t = Instant::now();
            let _ = world.observe();
            render += ms(t);
            let t = Instant::now();
            let action = task.oracle(&world);
            oracle += ms(t);
            if let Some(a) = action {
                let t = Instant::now();
                world.pick_place(&a.pick, &a.place);
                pp += ms(t);
            }
            let t = Instant::now();
            let r = run_episode(
                task.as_mut(),
                seed,
                Policy::Oracle,
                &EpisodeOptions::default(),
                &mut |_, _| {},
            )?;
            episode += ms(t);
            reward += r.total_reward;
            bar.inc(1);
        }
        let k = n as f64;
        rows.push(TaskTiming {
            task: name.clone(),
            episodes: n,
            reset_ms: reset / k,
            render_ms: render / k,
            oracle_ms: oracle / k,
            pick_place_ms: pp / k,
            episode_ms: episode / k,
            mean_reward: reward / k,
        });
    }
    bar.finish_and_clear();
    if args.json {
        println!(
            "{}",
            serde_json::to_string_pretty(
                &serde_json::json!({ "unit": "ms (wall clock, mean)", "tasks": rows })
            )?
        );
    } else {
        println!(
            "{:36} {:>9} {:>9} {:>9} {:>11} {:>11} {:>7}",
            "task (mean ms)", "reset", "render", "oracle", "pick-place", "episode", "reward"
        );
        for r in &rows {
            println!(
                "{:36} {:>9.1} {:>9.2} {:>9.2} {:>11.2} {:>11.1} {:>7.3}",
                r.task,
                r.reset_ms,
                r.render_ms,
                r.oracle_ms,
                r.pick_place_ms,
                r.episode_ms,
                r.mean_reward
            );
        }
        println!("({} episodes per task, test seeds from 10001)", n);
    }
    Ok(())
}
