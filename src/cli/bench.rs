//! `cliport bench`: timings of the stages of the product — the tabletop episode loop per task,
//! CLIP, one model act() with per-stage profile and peak memory, and evaluation throughput.

use clap::Args;
use cliport::episode::{run_episode, EpisodeOptions, Policy};
use cliport::render::{CameraRig, ObservationSource, WorldView};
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
    /// Which stage groups to time, comma-separated: tabletop, clip, model, eval, train (or all).
    /// `train` times training updates: samples per second and the share of time spent in
    /// matrix products.
    /// `model` times one act() of the `--preset` model (formula weights unless `--checkpoint`);
    /// `eval` times whole episodes per minute with the oracle (and with the model when
    /// `--checkpoint` is given).
    #[arg(long, default_value = "tabletop", value_delimiter = ',')]
    stages: Vec<String>,
    /// Model preset for the `model` stage: cliport (the original size), small, tiny or fast.
    #[arg(long, default_value = "cliport")]
    preset: String,
    /// Weights for the `model` and `eval` stages (our safetensors or an original .ckpt).
    #[arg(long)]
    checkpoint: Option<std::path::PathBuf>,
    /// Samples per update for the `train` stage (which times `--steps` updates of the
    /// `--preset` network, widened or narrowed by `--width-mult`, over a random CLIP).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    batch: u64,
    /// Timed updates of the `train` stage (after one warm-up update).
    #[arg(long, default_value_t = 10, value_parser = clap::value_parser!(u64).range(1..))]
    steps: u64,
    /// Width of the `train` stage's streams relative to the original (default: the preset's).
    #[arg(long)]
    width_mult: Option<f64>,
    /// The fewest channels any trainable layer of the `train` stage keeps (default: the
    /// preset's: 1, `fast8` 8).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=1024))]
    channel_floor: Option<u64>,
    // The `tabletop` stage with `cameras` also times the camera path per observation (the
    // scene's triangles, each camera's render, the fusion) and runs the episodes through it.
    #[command(flatten)]
    observation: super::observation_arg::ObservationArg,
}

const STAGES: [&str; 5] = ["tabletop", "clip", "model", "eval", "train"];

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
    /// The primitive (`World::act`: pick-and-place or push) of the expert's first action, settle included.
    pick_place_ms: f64,
    /// A whole expert episode (`run_episode`, reset included).
    episode_ms: f64,
    mean_reward: f64,
    /// With `--observation cameras`: the camera path of the first observation of each episode.
    #[serde(skip_serializing_if = "Option::is_none")]
    cameras: Option<CameraTiming>,
}

/// Mean wall-clock milliseconds of one observation through the cameras.
#[derive(Serialize, Default)]
struct CameraTiming {
    /// The scene's triangles (visual parts and the table), shared by the renders.
    mesh_ms: f64,
    /// Each camera's 640×480 RGB-D render, by camera name.
    render_ms: std::collections::BTreeMap<String, f64>,
    /// The three renders together.
    renders_ms: f64,
    /// Fusing the frames into the 320×160 maps (frame checks included).
    fusion_ms: f64,
    /// Mesh + renders + fusion: one observation.
    total_ms: f64,
    /// The fastest observation's total.
    best_total_ms: f64,
}

/// Times one observation of `world` through `rig`, adding to `acc`; returns its total.
fn time_cameras(rig: &CameraRig, world: &World, acc: &mut CameraTiming) -> anyhow::Result<f64> {
    let start = Instant::now();
    let t = Instant::now();
    let mesh = rig.mesh(world);
    acc.mesh_ms += ms(t);
    let mut frames = Vec::new();
    for (k, cam) in rig.set().cameras.iter().enumerate() {
        let t = Instant::now();
        frames.push(rig.render(&mesh, k));
        let d = ms(t);
        *acc.render_ms.entry(cam.name.clone()).or_default() += d;
        acc.renders_ms += d;
    }
    let t = Instant::now();
    let obs = rig.fuse(&frames)?;
    acc.fusion_ms += ms(t);
    let total = ms(start);
    acc.total_ms += total;
    std::hint::black_box(obs);
    Ok(total)
}

fn ms(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

fn bench_tabletop(args: &BenchArgs) -> anyhow::Result<serde_json::Value> {
    let names: Vec<String> = task_names()
        .into_iter()
        .filter(|n| args.task.as_ref().is_none_or(|t| n.contains(t.as_str())))
        .collect();
    if names.is_empty() {
        anyhow::bail!(
            "no task name contains `{}`; tasks are: {}",
            args.task.clone().unwrap_or_default(),
            task_names().join(", ")
        );
    }
    let n = args.episodes as usize;
    let source = args.observation.observation;
    let rig = CameraRig::ravens_d415();
    let opts = EpisodeOptions {
        observation: source,
        ..Default::default()
    };
    let bar = ProgressBar::new((names.len() * n) as u64);
    let mut rows = Vec::new();
    for name in &names {
        let mut task = make_task_in(name, Split::Test)?;
        let (mut reset, mut render, mut oracle, mut pp, mut episode, mut reward) =
            (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        let mut cameras = CameraTiming {
            best_total_ms: f64::INFINITY,
            ..Default::default()
        };
        for seed in split_seeds(Split::Test, n, None) {
            let mut world = World::new();
            let t = Instant::now();
            task.reset(&mut world, seed)?;
            reset += ms(t);
            let t = Instant::now();
            let _ = world.observe();
            render += ms(t);
            if source == ObservationSource::Cameras {
                let total = time_cameras(&rig, &world, &mut cameras)?;
                cameras.best_total_ms = cameras.best_total_ms.min(total);
            }
            let t = Instant::now();
            let action = task.oracle(&world);
            oracle += ms(t);
            if let Some(a) = action {
                let t = Instant::now();
                world.act(task.primitive(), &a.pick, &a.place);
                pp += ms(t);
            }
            let t = Instant::now();
            let r = run_episode(task.as_mut(), seed, Policy::Oracle, &opts)?;
            episode += ms(t);
            reward += r.total_reward;
            bar.inc(1);
        }
        let k = n as f64;
        let cameras = (source == ObservationSource::Cameras).then(|| {
            cameras.render_ms.values_mut().for_each(|v| *v /= k);
            CameraTiming {
                mesh_ms: cameras.mesh_ms / k,
                renders_ms: cameras.renders_ms / k,
                fusion_ms: cameras.fusion_ms / k,
                total_ms: cameras.total_ms / k,
                ..cameras
            }
        });
        rows.push(TaskTiming {
            task: name.clone(),
            episodes: n,
            reset_ms: reset / k,
            render_ms: render / k,
            oracle_ms: oracle / k,
            pick_place_ms: pp / k,
            episode_ms: episode / k,
            mean_reward: reward / k,
            cameras,
        });
    }
    bar.finish_and_clear();
    if !args.json {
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
        if source == ObservationSource::Cameras {
            println!(
                "{:36} {:>9} {:>23} {:>9} {:>9} {:>9}",
                "cameras per observation (mean ms)",
                "mesh",
                "renders front/left/right",
                "fusion",
                "total",
                "best"
            );
            for r in &rows {
                if let Some(c) = &r.cameras {
                    let each: Vec<String> =
                        c.render_ms.values().map(|v| format!("{v:.2}")).collect();
                    println!(
                        "{:36} {:>9.2} {:>23} {:>9.2} {:>9.2} {:>9.2}",
                        r.task,
                        c.mesh_ms,
                        each.join("/"),
                        c.fusion_ms,
                        c.total_ms,
                        c.best_total_ms
                    );
                }
            }
        }
        println!(
            "({} episodes per task, test seeds from 10001; episodes observe through {})",
            n, source
        );
    }
    Ok(serde_json::json!({
        "unit": "ms (wall clock, mean)",
        "observation": source.as_str(),
        "tasks": rows
    }))
}

fn secs(d: std::time::Duration) -> f64 {
    d.as_secs_f64()
}

/// Billions of multiply-adds.
fn gmac(macs: u64) -> f64 {
    macs as f64 * 1e-9
}

/// Floating-point operations per second (2 per multiply-add), in billions.
fn gflops(macs: u64, d: std::time::Duration) -> f64 {
    2.0 * gmac(macs) / d.as_secs_f64().max(1e-9)
}

fn bench_clip(args: &BenchArgs) -> anyhow::Result<serde_json::Value> {
    let t = cliport::diagnostics::clip_bench::clip_timings(3)?;
    let v = serde_json::json!({
        "unit": "ms (wall clock, median of 3)",
        "model": "RN50 (formula weights)",
        "tokenize_ms": secs(t.tokenize) * 1e3,
        "encode_text_ms": secs(t.encode_text) * 1e3,
        "encode_text_feature_ms": secs(t.encode_text_feature) * 1e3,
        "prepool_320x320_ms": secs(t.prepool_320) * 1e3,
    });
    if !args.json {
        println!(
            "clip RN50: tokenize {:.2} ms, text {:.1} ms (sentence feature only {:.1} ms), image prepool 320x320 {:.1} ms",
            secs(t.tokenize) * 1e3,
            secs(t.encode_text) * 1e3,
            secs(t.encode_text_feature) * 1e3,
            secs(t.prepool_320) * 1e3
        );
    }
    Ok(v)
}

fn bench_model(args: &BenchArgs) -> anyhow::Result<serde_json::Value> {
    use cliport::agent::CliportAgent;
    use cliport::diagnostics::process as profile;
    use cliport::model::ModelConfig;
    let built = Instant::now();
    let (mut agent, weights) = match &args.checkpoint {
        Some(p) => (
            cliport::eval::load_cliport_agent(p)?,
            p.display().to_string(),
        ),
        None => {
            let cfg = ModelConfig::preset(&args.preset).ok_or_else(|| {
                anyhow::anyhow!(
                    "unknown preset `{}`; presets are: {}",
                    args.preset,
                    ModelConfig::preset_names().join(", ")
                )
            })?;
            (
                CliportAgent::formula(&cfg)?,
                format!("formula weights, preset {}", args.preset),
            )
        }
    };
    let load_s = built.elapsed().as_secs_f64();
    let mut world = World::new();
    let mut task = make_task_in("packing-boxes-pairs-seen-colors", Split::Test)?;
    task.reset(&mut world, split_seeds(Split::Test, 1, None)[0])?;
    let obs = world.observe();
    let instruction = task.instruction();
    let mut runs = Vec::new();
    for _ in 0..2 {
        let (_, t) = agent.act_profiled(&obs, &instruction)?;
        runs.push(t);
    }
    let peak = profile::peak_rss_bytes().unwrap_or(0) as f64 / (1u64 << 30) as f64;
    let acts: Vec<serde_json::Value> = runs
        .iter()
        .map(|t| {
            serde_json::json!({
                "total_s": secs(t.total),
                "cpu_s": secs(t.cpu_total),
                "encode_text_s": secs(t.encode_text),
                "attention_s": secs(t.attention),
                "pick_softmax_s": secs(t.pick_softmax),
                "crops_s": secs(t.crops),
                "query_s": secs(t.query),
                "key_s": secs(t.key),
                "correlation_s": secs(t.correlation),
                "place_softmax_s": secs(t.place_softmax),
                "attention_gmac": gmac(t.macs.attention),
                "query_gmac": gmac(t.macs.query),
                "key_gmac": gmac(t.macs.key),
                "attention_gmac_computed": gmac(t.macs.attention_computed),
                "query_gmac_computed": gmac(t.macs.query_computed),
                "key_gmac_computed": gmac(t.macs.key_computed),
                "attention_gflops": gflops(t.macs.attention, t.attention),
                "query_gflops": gflops(t.macs.query, t.query),
                "key_gflops": gflops(t.macs.key, t.key),
                "attention_gflops_computed": gflops(t.macs.attention_computed, t.attention),
                "query_gflops_computed": gflops(t.macs.query_computed, t.query),
                "key_gflops_computed": gflops(t.macs.key_computed, t.key),
            })
        })
        .collect();
    let v = serde_json::json!({
        "weights": weights,
        "load_s": load_s,
        "acts": acts,
        "note": "act 1 includes encoding the instruction; act 2 reuses the cached text features",
        "peak_rss_gib": peak,
    });
    if !args.json {
        for (i, t) in runs.iter().enumerate() {
            println!(
                "model act {}: total {:.3} s wall, {:.3} s CPU | text {:.3} attention {:.3} crops {:.3} query {:.3} key {:.3} correlation {:.3} (s)",
                i + 1,
                secs(t.total),
                secs(t.cpu_total),
                secs(t.encode_text),
                secs(t.attention),
                secs(t.crops),
                secs(t.query),
                secs(t.key),
                secs(t.correlation)
            );
            println!(
                "  convolutions (GMAC the shapes imply / computed; effective GFLOP/s = implied work per second): attention {:.1} / {:.1} at {:.1}, query {:.1} / {:.1} at {:.1}, key {:.1} / {:.1} at {:.1} (the key stream runs beside the other two)",
                gmac(t.macs.attention),
                gmac(t.macs.attention_computed),
                gflops(t.macs.attention, t.attention),
                gmac(t.macs.query),
                gmac(t.macs.query_computed),
                gflops(t.macs.query, t.query),
                gmac(t.macs.key),
                gmac(t.macs.key_computed),
                gflops(t.macs.key, t.key),
            );
        }
        println!("model: {weights}; load {load_s:.1} s; peak RSS {peak:.2} GiB");
    }
    Ok(v)
}

fn bench_eval(args: &BenchArgs) -> anyhow::Result<serde_json::Value> {
    use cliport::eval::{eval_throughput, AgentSpec};
    let tasks: Vec<String> = task_names()
        .into_iter()
        .filter(|n| args.task.as_ref().is_none_or(|t| n.contains(t.as_str())))
        .collect();
    let mut specs = vec![AgentSpec::Oracle];
    if let Some(c) = &args.checkpoint {
        specs.push(AgentSpec::Cliport {
            weights: None,
            checkpoint: Some(c.clone()),
        });
    }
    let mut all = Vec::new();
    for spec in &specs {
        let n = if matches!(spec, AgentSpec::Oracle) {
            args.episodes as usize
        } else {
            1
        };
        for t in eval_throughput(&tasks, n, spec)? {
            if !args.json {
                println!(
                    "eval {:8} {:36} {:>8.1} episodes/min ({} episodes, mean reward {:.3})",
                    t.agent, t.task, t.episodes_per_minute, t.episodes, t.mean_reward
                );
            }
            all.push(t);
        }
    }
    Ok(serde_json::to_value(all)?)
}

fn bench_train(args: &BenchArgs) -> anyhow::Result<serde_json::Value> {
    let mut model = cliport::model::ModelConfig::preset(&args.preset).ok_or_else(|| {
        anyhow::anyhow!(
            "unknown --preset `{}`; known: {}",
            args.preset,
            cliport::model::ModelConfig::preset_names().join(", ")
        )
    })?;
    if let Some(w) = args.width_mult {
        if !(w.is_finite() && w > 0.0 && w <= 1.0) {
            anyhow::bail!("--width-mult must be in (0, 1], got {w}");
        }
        model.width_mult = w;
    }
    if let Some(f) = args.channel_floor {
        model.channel_floor = f as usize;
    }
    let bar = ProgressBar::new_spinner();
    bar.set_message(format!(
        "timing {} updates of batch {} ({} at width {})",
        args.steps, args.batch, model.name, model.width_mult
    ));
    bar.enable_steady_tick(std::time::Duration::from_millis(200));
    cliport::allocator::keep_freed_memory();
    let t = cliport::train::throughput::measure(model, args.batch as usize, args.steps as usize)?;
    bar.finish_and_clear();
    if !args.json {
        println!(
            "train: {} (width {}, {} trainable values), batch {} in {} shard(s), {} thread(s): {:.3} s/update, {:.2} samples/s; \
             matrix products {:.0} % of the CPU time ({:.1} GMAC/s), direct convolutions {:.0} % ({:.1} GMAC/s); CPU {:.2}× wall",
            t.preset,
            t.width_mult,
            t.trainable_values,
            t.batch,
            t.shards,
            t.op_threads,
            t.seconds_per_step,
            t.samples_per_second,
            100.0 * t.matmul_share,
            t.matmul_gmacs,
            100.0 * t.direct_share,
            t.direct_gmacs,
            t.cpu_per_wall
        );
    }
    Ok(serde_json::to_value(t)?)
}

pub fn main(args: BenchArgs) -> anyhow::Result<()> {
    let mut stages: Vec<String> = Vec::new();
    for s in &args.stages {
        let s = s.trim();
        if s == "all" {
            stages.extend(STAGES.iter().map(|x| x.to_string()));
        } else if STAGES.contains(&s) {
            stages.push(s.to_string());
        } else {
            anyhow::bail!(
                "unknown stage `{s}`; stages are: {} (or all)",
                STAGES.join(", ")
            );
        }
    }
    match &args.checkpoint {
        Some(c) => super::prefer_threads_for(&cliport::eval::AgentSpec::Cliport {
            weights: None,
            checkpoint: Some(c.clone()),
        }),
        None => {
            cliport::threads::fix_op_threads(None);
        }
    }
    let mut out = serde_json::Map::new();
    for s in &stages {
        let v = match s.as_str() {
            "tabletop" => bench_tabletop(&args)?,
            "clip" => bench_clip(&args)?,
            "model" => bench_model(&args)?,
            "train" => bench_train(&args)?,
            _ => bench_eval(&args)?,
        };
        out.insert(s.clone(), v);
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&out)?);
    }
    Ok(())
}
