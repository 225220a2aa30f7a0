//! `cliport run "<instruction>"`: ground the instruction to a task scene, run one episode and
//! print every pick and place.

use anyhow::Context;
use clap::Args;
use cliport::agent::Agent;
use cliport::cameras::write_capture;
use cliport::episode::{run_prepared_episode, EpisodeOptions, Policy, StepRecord};
use cliport::eval::{build_agent, default_bundle, AgentSpec, DEFAULT_BUNDLE};
use cliport::render::{CameraRig, ObservationSource};
use cliport::sim::World;
use cliport::tasks::{ground_instruction, make_task, FIRST_TEST_SEED};
use cliport::viz::EpisodeRecorder;
use cliport::vocab::Action;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct RunArgs {
    /// What to do, e.g. "pack the gray blocks in the brown box", "put the red blocks in a green
    /// bowl", "pack the heart in the brown box". The task whose templates match is chosen and its
    /// scene is built to contain what the instruction names.
    instruction: String,
    /// Who acts: `cliport` (the learned agent) or `oracle` (the scripted expert). Default:
    /// `cliport` with --weights/--checkpoint, else with the bundle shipped in
    /// weights/tabletop-fast (or $CLIPORT_WEIGHTS); `oracle` when there is none.
    #[arg(long)]
    agent: Option<String>,
    /// Weights folder for `--agent cliport` (config.json, model.safetensors, tokenizer.json);
    /// default: the shipped bundle.
    #[arg(long)]
    weights: Option<PathBuf>,
    /// Checkpoint file for `--agent cliport`.
    #[arg(long)]
    checkpoint: Option<PathBuf>,
    /// Use this task variant instead of the one the instruction matches.
    #[arg(long)]
    task: Option<String>,
    /// Scene seed (even = training colours/shapes, odd = evaluation ones).
    #[arg(long, default_value_t = FIRST_TEST_SEED)]
    seed: u64,
    /// Step budget instead of the task's own.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    max_steps: Option<u64>,
    /// Save pictures of the episode in DIR: step-NNN.png per step (colour map, the agent's
    /// pick and place heatmaps, the chosen pick and place with the rotation), final.png and an
    /// animated episode.gif.
    #[arg(long, value_name = "DIR")]
    save_dir: Option<PathBuf>,
    #[command(flatten)]
    observation: super::observation_arg::ObservationArg,
    /// With --observation cameras: save each step's three camera renders as a capture folder
    /// DIR/step-NNN/ (`<camera>-color.png`, `<camera>-depth.png` in uint16 millimetres,
    /// cameras.json), which `cliport fuse` and `cliport act` read.
    #[arg(long, value_name = "DIR")]
    save_cameras: Option<PathBuf>,
}

/// Who acts and how the output names it: the agent `None` = the scripted expert. With no
/// `--agent`, `--weights` or `--checkpoint`, the shipped bundle acts when there is one.
fn agent_from_args(args: &RunArgs) -> anyhow::Result<(Option<Box<dyn Agent>>, String)> {
    let named = args.weights.is_some() || args.checkpoint.is_some();
    let spec = match args.agent.as_deref() {
        Some("oracle") if named => anyhow::bail!(
            "--weights/--checkpoint only apply to --agent cliport (the oracle needs no weights)"
        ),
        Some("oracle") => AgentSpec::Oracle,
        Some("cliport") => AgentSpec::Cliport {
            weights: args.weights.clone(),
            checkpoint: args.checkpoint.clone(),
        },
        Some(other) => anyhow::bail!("unknown agent `{other}`; expected `oracle` or `cliport`"),
        None if named => AgentSpec::Cliport {
            weights: args.weights.clone(),
            checkpoint: args.checkpoint.clone(),
        },
        None => match default_bundle()? {
            Some(dir) => AgentSpec::Cliport {
                weights: Some(dir),
                checkpoint: None,
            },
            None => {
                eprintln!(
                    "note: no learned bundle found in weights/{DEFAULT_BUNDLE}, so the scripted \
                     expert acts; give --weights DIR or --checkpoint FILE to run the learned agent"
                );
                AgentSpec::Oracle
            }
        },
    };
    let line = match &spec {
        AgentSpec::Oracle => "oracle (the scripted expert)".to_string(),
        AgentSpec::Cliport {
            weights: Some(w), ..
        } => format!("cliport (weights {})", w.display()),
        AgentSpec::Cliport {
            checkpoint: Some(c),
            ..
        } => format!("cliport (checkpoint {})", c.display()),
        AgentSpec::Cliport { .. } => format!(
            "cliport (weights {})",
            spec.weights_label().unwrap_or_default()
        ),
    };
    super::prefer_threads_for(&spec);
    Ok((build_agent(&spec)?, line))
}

fn describe(a: &Action) -> String {
    let p = |pose: &cliport::vocab::Pose| {
        format!(
            "({:.3}, {:.3}, {:.3}) m",
            pose.position[0], pose.position[1], pose.position[2]
        )
    };
    format!(
        "pick px (row {}, col {}) at {} conf {:.2} | place px (row {}, col {}) at {} yaw {:.1}° (rotation {}) conf {:.2}",
        a.pick_px.row,
        a.pick_px.col,
        p(&a.pick),
        a.pick_confidence,
        a.place_px.row,
        a.place_px.col,
        p(&a.place),
        a.place.yaw().to_degrees(),
        a.rot.k,
        a.place_confidence
    )
}

/// The instruction as the agent will hear it: refuses an empty one; one longer than CLIP's
/// 77-token context is cut to the longest word prefix that fits, with a warning.
pub(crate) fn checked_instruction(text: &str) -> anyhow::Result<String> {
    if text.trim().is_empty() {
        anyhow::bail!(
            "the instruction is empty; say what to do, e.g. \"pack the gray blocks in the brown box\""
        );
    }
    let tok = cliport::clip::ClipTokenizer::bundled()?;
    let (_, cut) = tok.encode_truncated(text)?;
    if !cut {
        return Ok(text.to_string());
    }
    let words: Vec<&str> = text.split_whitespace().collect();
    let mut keep = words.len();
    while keep > 0 && tok.encode(&words[..keep].join(" ")).is_err() {
        keep -= 1;
    }
    let short = words[..keep].join(" ");
    eprintln!(
        "warning: the instruction has {} tokens, more than CLIP's context of 77; \
         the agent hears only: \"{short}\"",
        tok.encode_unpadded(text)?.len()
    );
    Ok(short)
}

pub fn main(mut args: RunArgs) -> anyhow::Result<()> {
    let observation = args.observation.observation;
    if args.save_cameras.is_some() && observation != ObservationSource::Cameras {
        anyhow::bail!(
            "--save-cameras saves the camera renders the agent sees; add --observation cameras"
        );
    }
    args.instruction = checked_instruction(&args.instruction)?;
    let (mut agent, agent_line) = agent_from_args(&args)?;
    let grounding = ground_instruction(&args.instruction, args.task.as_deref())?;
    for w in &grounding.warnings {
        eprintln!("warning: {w}");
    }
    let mut task = make_task(&grounding.task)?;
    let mut world = World::new();
    let warnings = task
        .reset_with(&mut world, args.seed, &grounding.slots)
        .with_context(|| format!("building the `{}` scene", grounding.task))?;
    for w in &warnings {
        eprintln!("warning: {w}");
    }
    // The agent hears the user's words when they matched a task; otherwise the task's own goal.
    let template = (!grounding.slots.is_empty() && !args.instruction.contains(['{', '}']))
        .then(|| args.instruction.clone());
    println!("task: {} (seed {})", grounding.task, args.seed);
    println!("agent: {agent_line}");
    println!("goal: {}", task.instruction());
    let opts = EpisodeOptions {
        max_steps: args.max_steps.map(|n| n as usize),
        template,
        observation,
        keep_camera_frames: args.save_cameras.is_some(),
    };
    println!("observation: {observation}");
    let policy = match agent.as_deref_mut() {
        Some(a) => Policy::Agent(a),
        None => Policy::Oracle,
    };
    if let Some(dir) = &args.save_dir {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("--save-dir {}: cannot create the folder", dir.display()))?;
    }
    if let Some(dir) = &args.save_cameras {
        std::fs::create_dir_all(dir).with_context(|| {
            format!("--save-cameras {}: cannot create the folder", dir.display())
        })?;
    }
    let rig = CameraRig::ravens_d415();
    let mut camera_error: Option<anyhow::Error> = None;
    let mut recorder = args.save_dir.as_deref().map(EpisodeRecorder::new);
    let mut last = 0.0;
    let result = run_prepared_episode(
        task.as_mut(),
        &mut world,
        args.seed,
        policy,
        &opts,
        &mut |s: &StepRecord, affordances| {
            if let Some(r) = recorder.as_mut() {
                r.on_step(
                    s.index,
                    &s.obs,
                    &s.instruction,
                    &s.action,
                    affordances,
                    s.reward,
                );
            }
            if let (Some(dir), Some(frames)) = (&args.save_cameras, &s.frames) {
                let at = dir.join(format!("step-{:03}", s.index + 1));
                if let Err(e) = write_capture(&at, rig.set(), frames) {
                    camera_error.get_or_insert(
                        anyhow::Error::new(e)
                            .context(format!("--save-cameras: writing {}", at.display())),
                    );
                }
            }
            println!("step {}: {}", s.index + 1, describe(&s.action));
            println!(
                "        reward {:+.3} (total {:.3})",
                s.reward - last,
                s.reward
            );
            last = s.reward;
            match &s.picked_object {
                None => println!("        nothing picked: {}", missed_pick(s.outcome.touched)),
                Some(object) => println!("        picked: {object} ({})", s.pick_role),
            }
        },
    )?;
    if let Some(e) = camera_error {
        return Err(e);
    }
    if let Some(dir) = &args.save_cameras {
        let at = dir.join("final");
        rig.save(&world, &at)
            .with_context(|| format!("--save-cameras: writing {}", at.display()))?;
        eprintln!(
            "camera captures: {}/step-NNN and {}/final",
            dir.display(),
            dir.display()
        );
    }
    if let Some(mut r) = recorder {
        r.on_final(
            &result.final_observation,
            &result.instruction,
            result.steps,
            result.total_reward,
        );
        let dir = r.dir().to_path_buf();
        r.finish()?;
        eprintln!("pictures: {}", dir.display());
    }
    if result.missed_picks > 1 && !result.success {
        eprintln!(
            "note: {} pick(s) held nothing; a missed pick leaves the scene as it was, so the \
             agent chooses it again",
            result.missed_picks
        );
    }
    if result.oracle_gave_up {
        eprintln!("warning: the expert found nothing visible to pick and stopped");
    }
    println!(
        "picks: {} of a goal object, {} of another object, {} holding nothing",
        result.picked_goal, result.picked_other, result.missed_picks
    );
    println!(
        "final score: {:.3} after {} step(s) — {}",
        result.total_reward,
        result.steps,
        if result.success {
            "solved"
        } else {
            "not solved"
        }
    );
    Ok(())
}

/// Why a pick held nothing, for people.
fn missed_pick(touched: cliport::sim::Touch) -> &'static str {
    use cliport::sim::Touch;
    match touched {
        Touch::Table => "the suction cup (or the push's start) came down on the table",
        Touch::Object(_) => "the suction cup touched a fixed object (a box, a bowl, a kit)",
        Touch::Nothing => "nothing below the suction cup (off the table)",
    }
}
