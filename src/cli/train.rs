//! `cliport train`: fine-tunes the CLIPort streams (spatial streams, LingUNet decoders, fusion
//! and projection layers; CLIP frozen) on oracle demonstrations from `cliport demos`.

use anyhow::{bail, Context};
use clap::Args;
use cliport::model::ModelConfig;
use cliport::train::trainer::{checkpoint_step, replace_dir};
use cliport::train::{
    validate, AdamWParams, ClipSource, DemoPool, DrawPlan, PickLabel, Prefetcher, TrainSettings,
    Trainer,
};
use indicatif::{ProgressBar, ProgressStyle};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;

#[derive(Args, Debug)]
pub struct TrainArgs {
    /// Demonstration folders written by `cliport demos` (repeat for multi-task training: each
    /// step picks a folder uniformly, then an episode, then one of its actions).
    #[arg(long = "data", required = true, num_args = 1..)]
    data: Vec<PathBuf>,
    /// Run folder: checkpoints `ckpt-NNNNNNN/`, `best/`, `latest`, `log.jsonl`, `config.json`.
    #[arg(long)]
    out: PathBuf,
    /// Model size: `tiny` (tiny CLIP, 1/16 width), `fast` (`tiny` on the observation 2× coarser,
    /// crop 32, 12 rotations), `small` (CLIP RN50, 1/4 width) or `cliport`.
    #[arg(long, default_value = "tiny")]
    preset: String,
    /// Frozen CLIP weights (safetensors with OpenAI names, e.g. from `cliport pretrain-clip`;
    /// its `clip.json` config beside it replaces the preset's CLIP). Without it the CLIP is
    /// random: fine for a smoke run, useless for a policy.
    #[arg(long)]
    clip: Option<PathBuf>,
    /// Total steps (updates); with --resume, the run continues up to this step.
    #[arg(long, default_value_t = 1000)]
    steps: u64,
    /// Samples per update (the loss is their mean). 1 is the original protocol; a larger batch
    /// runs the network once on all of them (each sample gets its own BatchNorm statistics, so
    /// the gradient is the mean of the B single-sample gradients). With more than one thread
    /// (`--threads`), a batch splits into one shard per thread, each on its own core: on this
    /// project's 2-core machine (AVX-512) the `fast` network trained 30–37 samples/s with
    /// `--threads 2 --batch 4`, and 19–23 with `--threads 1 --batch 4`, in rounds where the
    /// version before batches ran 2.3–2.7 (the machine's speed varies). With --resume:
    /// changes the run's batch from the resumed step on (recorded in log.jsonl); without, the
    /// run keeps its own [default: 1].
    #[arg(long)]
    batch: Option<usize>,
    /// Pick label: `one-hot` (the cell the expert drew, the original) or `soft` (uniform over
    /// every cell the expert could have drawn: the picked object's visible top; needs episode
    /// files that store pick masks, as `cliport demos` writes them). With --resume: changes the
    /// run's label (recorded in log.jsonl) [default: one-hot].
    #[arg(long, value_enum)]
    pick_label: Option<PickLabelArg>,
    /// Memory budget (GiB) of the demonstrations decoded once and kept in memory; episodes
    /// beyond it are read from disk when drawn.
    #[arg(long, default_value_t = 8.0)]
    cache_gb: f64,
    /// Memory (GiB) the run may use [default: 90 % of this machine's]. A run whose estimate
    /// (the demonstrations it keeps, the network, and --batch samples of activations, about
    /// 108 MB each for `fast`) exceeds it is refused before it starts.
    #[arg(long)]
    max_memory_gb: Option<f64>,
    /// AdamW learning rate (the original: Adam at 1e-4) [default: 1e-4]. With --resume it
    /// replaces the run's rate from the resumed step on (a step schedule); without, the run
    /// keeps its own.
    #[arg(long)]
    lr: Option<f64>,
    /// AdamW decoupled weight decay (0 = the original's Adam).
    #[arg(long, default_value_t = 0.0)]
    weight_decay: f64,
    /// AdamW epsilon. The original's losses are means over all 51 200 (pick) and R·51 200
    /// (place) entries, so gradients of early layers are ~1e-9 and the default 1e-8 damps
    /// their updates; 1e-12 makes every update scale-free.
    #[arg(long, default_value_t = 1e-8)]
    adam_eps: f64,
    /// Seed of the initial weights, of the record drawn at each step and its augmentation.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Place rotations (36 in the original); fewer makes training cheaper.
    #[arg(long)]
    rotations: Option<usize>,
    /// Width of the trainable streams relative to the original (1.0): the preset's own is
    /// 0.0625 for `tiny`/`fast`, 0.25 for `small`. A wider stream learns more per step at a
    /// higher step cost. Not with --init-from (the network is the checkpoint's).
    #[arg(long)]
    width_mult: Option<f64>,
    /// The fewest channels any trainable layer keeps after --width-mult scales it (default: the
    /// preset's: 1, `fast8` 8): the decoder's, the laterals' and the heads' narrow layers get
    /// this many. Not with --init-from.
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=1024))]
    channel_floor: Option<u64>,
    /// Use only the first N episodes of each folder.
    #[arg(long)]
    demos: Option<usize>,
    /// Turn off the SE(2) augmentation (spec §15.1).
    #[arg(long)]
    no_augment: bool,
    /// Save a checkpoint every K steps (and at the end).
    #[arg(long, default_value_t = 500)]
    save_every: u64,
    /// Val-split episodes per task at each checkpoint (mean reward picks `best/`; 0 = none).
    #[arg(long, default_value_t = 5)]
    val_episodes: usize,
    /// Step budget of a validation episode (default: the task's own).
    #[arg(long)]
    val_max_steps: Option<usize>,
    /// Tasks to validate on (default: the tasks of the --data folders).
    #[arg(long = "val-task")]
    val_tasks: Vec<String>,
    /// Start a new run from the trained weights of another run's checkpoint folder (e.g.
    /// RUN/ckpt-0006000) or of a weights folder (e.g. weights/tabletop-fast, with `--clip
    /// weights/tabletop-fast/model.safetensors` for its CLIP), with a fresh optimiser at step
    /// 0: to fine-tune over another --clip or other data. The network (preset, rotations) is
    /// the checkpoint's. The new run draws samples of its own (its sample seed mixes in a
    /// fingerprint of the parent's weights), not a replay of its parent's.
    #[arg(long, value_name = "CKPT", conflicts_with = "resume")]
    init_from: Option<PathBuf>,
    /// Continue the run in --out from its latest checkpoint (weights, optimiser moments, step).
    #[arg(long)]
    resume: bool,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum PickLabelArg {
    OneHot,
    Soft,
}

impl From<PickLabelArg> for PickLabel {
    fn from(a: PickLabelArg) -> Self {
        match a {
            PickLabelArg::OneHot => PickLabel::OneHot,
            PickLabelArg::Soft => PickLabel::Soft,
        }
    }
}

#[derive(serde::Serialize, serde::Deserialize)]
struct Best {
    step: u64,
    val_mean: f64,
}

/// The original's Adam learning rate.
const DEFAULT_LR: f64 = 1e-4;

fn check_lr(lr: f64) -> anyhow::Result<()> {
    if !(lr.is_finite() && lr > 0.0) {
        bail!("--lr must be a positive number (found {lr})");
    }
    Ok(())
}

pub fn main(args: TrainArgs) -> anyhow::Result<()> {
    if args.batch == Some(0) {
        bail!("--batch must be at least 1");
    }
    if !(args.cache_gb.is_finite() && args.cache_gb >= 0.0) {
        bail!(
            "--cache-gb must be a number of GiB ≥ 0 (found {})",
            args.cache_gb
        );
    }
    let cache_bytes = (args.cache_gb * (1u64 << 30) as f64) as usize;
    let pool = DemoPool::open(&args.data, args.demos)?.with_cache_bytes(cache_bytes);
    let val_tasks = if args.val_tasks.is_empty() {
        pool.tasks()
    } else {
        args.val_tasks.clone()
    };
    let latest_file = args.out.join("latest");
    let mut resume_changes: Vec<String> = Vec::new();
    let mut trainer = if args.resume {
        let name = std::fs::read_to_string(&latest_file).with_context(|| {
            format!(
                "--resume: `{}` has no `latest` checkpoint pointer; start without --resume",
                args.out.display()
            )
        })?;
        let dir = args.out.join(name.trim());
        let mut t = Trainer::resume(&dir)
            .with_context(|| format!("cannot resume from `{}`", dir.display()))?;
        eprintln!("resuming from `{}` at step {}", dir.display(), t.step());
        if let Some(lr) = args.lr {
            check_lr(lr)?;
            eprintln!(
                "learning rate {} → {lr} from step {}",
                t.settings().optim.lr,
                t.step()
            );
            t.set_lr(lr);
        }
        let mut changes = Vec::new();
        if let Some(b) = args.batch {
            if b != t.settings().batch {
                changes.push(format!("batch {} → {b}", t.settings().batch));
                t.set_batch(b)?;
            }
        }
        if let Some(l) = args.pick_label.map(PickLabel::from) {
            if l != t.settings().pick_label {
                changes.push(format!("pick label {:?} → {l:?}", t.settings().pick_label));
                t.set_pick_label(l);
            }
        }
        check_memory(&args, &t.settings().model, t.settings().batch, &pool)?;
        for c in &changes {
            eprintln!("{c} from step {}", t.step());
        }
        resume_changes = changes;
        t
    } else {
        if latest_file.exists() {
            bail!(
                "`{}` already holds a run; add --resume to continue it or pick another --out",
                args.out.display()
            );
        }
        let mut model = match &args.init_from {
            Some(ckpt) => Trainer::model_of_checkpoint(ckpt)
                .with_context(|| format!("--init-from `{}`", ckpt.display()))?,
            None => ModelConfig::preset(&args.preset).with_context(|| {
                format!(
                    "unknown --preset `{}`; known: {}",
                    args.preset,
                    ModelConfig::preset_names().join(", ")
                )
            })?,
        };
        if let Some(lr) = args.lr {
            check_lr(lr)?;
        }
        if let Some(r) = args.rotations {
            if r == 0 {
                bail!("--rotations must be at least 1");
            }
            model.n_rotations = r;
        }
        if let Some(w) = args.width_mult {
            if args.init_from.is_some() {
                bail!("--width-mult cannot change the network of --init-from");
            }
            if !(w.is_finite() && w > 0.0 && w <= 1.0) {
                bail!("--width-mult must be in (0, 1], got {w}");
            }
            model.width_mult = w;
        }
        if let Some(f) = args.channel_floor {
            if args.init_from.is_some() {
                bail!("--channel-floor cannot change the network of --init-from");
            }
            model.channel_floor = f as usize;
        }
        if let Some(file) = &args.clip {
            if !file.is_file() {
                bail!("cannot read --clip `{}`: no such file", file.display());
            }
            let sidecar = file.with_file_name("clip.json");
            if sidecar.exists() {
                let text = std::fs::read_to_string(&sidecar)
                    .with_context(|| format!("cannot read `{}`", sidecar.display()))?;
                model.clip = serde_json::from_str(&text)
                    .with_context(|| format!("`{}` is not a CLIP config", sidecar.display()))?;
            }
        }
        check_memory(&args, &model, args.batch.unwrap_or(1), &pool)?;
        if args.pick_label == Some(PickLabelArg::Soft) {
            pool.check_soft_labels()?;
        }
        // Everything checkable is checked: only now does the run folder appear, and a failure
        // while setting it up removes what this call created.
        let created = !args.out.exists();
        std::fs::create_dir_all(&args.out)
            .with_context(|| format!("cannot create `{}`", args.out.display()))?;
        let undo = |e: anyhow::Error| {
            if created {
                let _ = std::fs::remove_dir_all(&args.out);
            }
            e
        };
        let clip = match &args.clip {
            Some(file) => {
                copy_atomic(file, &args.out.join("clip.safetensors")).map_err(undo)?;
                ClipSource::File(PathBuf::from("../clip.safetensors"))
            }
            None => {
                eprintln!("warning: no --clip given: the frozen CLIP is random (a smoke run, not a policy)");
                ClipSource::Random { seed: args.seed }
            }
        };
        let settings = TrainSettings {
            model,
            optim: AdamWParams {
                lr: args.lr.unwrap_or(DEFAULT_LR),
                weight_decay: args.weight_decay,
                eps: args.adam_eps,
                ..Default::default()
            },
            seed: args.seed,
            augment: !args.no_augment,
            clip,
            pick_label: args.pick_label.map(PickLabel::from).unwrap_or_default(),
            batch: args.batch.unwrap_or(1),
            draw_seed: None,
        };
        let config = serde_json::json!({ "settings": settings, "data": args.data, "demos_per_folder": pool.counts(), "init_from": args.init_from });
        write_atomic(
            &args.out.join(cliport::bundle::BUNDLE_CONFIG),
            serde_json::to_string_pretty(&config)?.as_bytes(),
        )
        .map_err(undo)?;
        // The relative CLIP path is resolved from a checkpoint folder inside --out.
        let base = args.out.join("ckpt");
        match &args.init_from {
            Some(ckpt) => Trainer::init_from(settings, &base, ckpt),
            None => Trainer::new(settings, &base),
        }
        .map_err(|e| undo(e.into()))?
    };
    let start = trainer.step();
    let log_path = args.out.join("log.jsonl");
    truncate_log(&log_path, start)?;
    let mut log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&log_path)?;
    for c in &resume_changes {
        writeln!(
            log,
            "{}",
            serde_json::json!({ "step": start, "event": "resume", "change": c })
        )?;
    }
    if args.resume && trainer.settings().pick_label == PickLabel::Soft {
        pool.check_soft_labels()?;
    }
    let best_path = args.out.join("best.json");
    let mut best: Option<Best> = std::fs::read_to_string(&best_path)
        .ok()
        .and_then(|s| serde_json::from_str(&s).ok());

    let s = trainer.settings().clone();
    eprintln!(
        "training `{}` ({} trainable values, {} rotations, batch {}, {:?} pick label) on {} folder(s) {:?}, steps {start}..{}",
        s.model.name,
        trainer.store().trainable_count(),
        s.model.n_rotations,
        s.batch,
        s.pick_label,
        pool.counts().len(),
        pool.counts(),
        args.steps
    );
    let bar = ProgressBar::new(args.steps);
    bar.set_style(
        ProgressStyle::with_template(
            "{bar:30} {pos}/{len} steps  {msg}  [{elapsed_precise}, eta {eta}]",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_position(start);
    let mut ema: Option<f32> = None;
    // Decoding, drawing and augmenting run ahead on their own thread.
    let mut prefetch = Prefetcher::start(Arc::new(pool), DrawPlan::continuing(&trainer), 2);
    while trainer.step() < args.steps {
        let step = trainer.step();
        let batch = prefetch.next_batch()?;
        let st = trainer
            .train_batch(&batch)
            .with_context(|| format!("step {}", step + 1))?;
        let nll = st.pick_nll + st.place_nll;
        ema = Some(ema.map_or(nll, |e| 0.95 * e + 0.05 * nll));
        writeln!(log, "{}", serde_json::to_string(&st)?)?;
        bar.set_position(st.step);
        bar.set_message(format!(
            "nll {:.3} (avg {:.3}), {:.2} s/step, {:.1} samples/s",
            nll,
            ema.unwrap_or(nll),
            st.seconds,
            st.batch as f64 / st.seconds.max(1e-9)
        ));
        if st.step % args.save_every.max(1) == 0 || st.step == args.steps {
            let name = format!("ckpt-{:07}", st.step);
            let dir = args.out.join(&name);
            trainer.save(&dir)?;
            write_atomic(&latest_file, name.as_bytes())?;
            if args.val_episodes > 0 {
                bar.set_message(format!(
                    "validating {} episodes × {} tasks",
                    args.val_episodes,
                    val_tasks.len()
                ));
                let rep = validate(
                    trainer.inference_model()?,
                    &val_tasks,
                    args.val_episodes,
                    args.val_max_steps,
                )?;
                writeln!(
                    log,
                    "{}",
                    serde_json::json!({ "step": st.step, "val": rep })
                )?;
                bar.println(format!(
                    "step {}: val mean reward {:.3} {:?}",
                    st.step, rep.mean, rep.per_task
                ));
                if best.as_ref().is_none_or(|b| rep.mean > b.val_mean) {
                    copy_dir_atomic(&dir, &args.out.join("best"))?;
                    let b = Best {
                        step: st.step,
                        val_mean: rep.mean,
                    };
                    write_atomic(&best_path, serde_json::to_string(&b)?.as_bytes())?;
                    best = Some(b);
                }
            }
        }
    }
    bar.finish();
    if let Some(b) = &best {
        eprintln!(
            "best checkpoint: step {} (val mean reward {:.3}) in `{}`",
            b.step,
            b.val_mean,
            args.out.join("best").display()
        );
    }
    eprintln!(
        "latest checkpoint: step {} in `{}`",
        checkpoint_step(&args.out.join(std::fs::read_to_string(&latest_file)?.trim()))?,
        args.out.display()
    );
    Ok(())
}

/// Refuses a run whose estimated memory ([`cliport::train::memory`]) exceeds
/// `--max-memory-gb` (default: 90 % of the machine's), naming what takes it.
fn check_memory(
    args: &TrainArgs,
    model: &ModelConfig,
    batch: usize,
    pool: &DemoPool,
) -> anyhow::Result<()> {
    use cliport::train::memory;
    let gib = (1u64 << 30) as f64;
    let cap = match args.max_memory_gb {
        Some(g) if g.is_finite() && g > 0.0 => (g * gib) as u64,
        Some(g) => bail!("--max-memory-gb must be a positive number of GiB (found {g})"),
        None => match memory::physical_bytes() {
            Some(b) => b / 10 * 9,
            None => return Ok(()),
        },
    };
    let cache = pool.disk_bytes().min((args.cache_gb * gib) as u64);
    let need = memory::run_bytes(model, batch, cache);
    if need > cap {
        bail!(
            "--batch {batch} needs about {:.1} GiB ({:.2} GiB per sample of the `{}` network at \
             width {}, plus {:.1} GiB of kept demonstrations), more than the {:.1} GiB allowed \
             (--max-memory-gb); use a smaller --batch or --cache-gb",
            need as f64 / gib,
            memory::sample_bytes(model) as f64 / gib,
            model.name,
            model.width_mult,
            cache as f64 / gib,
            cap as f64 / gib
        );
    }
    Ok(())
}

/// Keeps only the log lines of steps ≤ `step` (a resumed run rewrites what followed its
/// checkpoint).
fn truncate_log(path: &Path, step: u64) -> anyhow::Result<()> {
    let Ok(text) = std::fs::read_to_string(path) else {
        return Ok(());
    };
    let kept: Vec<&str> = text
        .lines()
        .filter(|l| {
            serde_json::from_str::<serde_json::Value>(l)
                .ok()
                .and_then(|v| v.get("step").and_then(|s| s.as_u64()))
                .is_some_and(|s| s <= step)
        })
        .collect();
    let mut out = kept.join("\n");
    if !out.is_empty() {
        out.push('\n');
    }
    write_atomic(path, out.as_bytes())
}

fn write_atomic(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    cliport::atomic_file::atomic_write(path, bytes)
        .with_context(|| format!("cannot write `{}`", path.display()))
}

fn copy_atomic(from: &Path, to: &Path) -> anyhow::Result<()> {
    let bytes =
        std::fs::read(from).with_context(|| format!("cannot read --clip `{}`", from.display()))?;
    write_atomic(to, &bytes)
}

fn copy_dir_atomic(from: &Path, to: &Path) -> anyhow::Result<()> {
    let tmp = to.with_extension("tmp");
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp)?;
    for e in std::fs::read_dir(from)? {
        let e = e?;
        std::fs::copy(e.path(), tmp.join(e.file_name()))?;
    }
    replace_dir(&tmp, to)?;
    Ok(())
}
