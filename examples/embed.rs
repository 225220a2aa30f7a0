//! A program that embeds cliport as a library: it loads the shipped agent through the prelude,
//! runs one episode of a packing task on the first test seed, and prints what each pick held
//! and the score. Run it with `cargo run --release --example embed`; it builds with the lean
//! library too (`--no-default-features`).

use cliport::prelude::*;

fn main() -> Result<()> {
    let weights = default_weights()?;
    let mut agent = CliportAgent::load(&weights, None)?;
    let task_name = "packing-boxes-pairs-seen-colors";
    let mut task = make_task_in(task_name, Split::Test)?;
    let seed = 10001;
    let result = run_episode_with(
        task.as_mut(),
        seed,
        Policy::Agent(&mut agent),
        &EpisodeOptions::default(),
        &mut |step, _| {
            let held = step
                .picked_object
                .as_ref()
                .map(|o| o.to_string())
                .unwrap_or_else(|| "nothing".into());
            println!(
                "step {}: pick ({}, {}) held {held}; reward so far {:.3}",
                step.index + 1,
                step.action.pick_px.row,
                step.action.pick_px.col,
                step.reward
            );
        },
    )?;
    println!("task {task_name}, seed {seed}: \"{}\"", result.instruction);
    println!(
        "score {:.3} after {} step(s){}",
        result.total_reward,
        result.steps,
        if result.success { ", solved" } else { "" }
    );
    Ok(())
}
