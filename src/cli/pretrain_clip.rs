//! `cliport pretrain-clip`: a small "tabletop CLIP" (the same CLIP code: modified-ResNet image
//! tower, causal text transformer, CLIP's BPE tokenizer) trained contrastively on renders from
//! our simulator — every palette colour × block / bowl / kitting shape and the brown box —
//! paired with paraphrased captions. Its output is the frozen encoder of `cliport train --clip`.

use anyhow::{bail, Context};
use clap::Args;
use cliport::clip::ClipConfig;
use cliport::train::clip_data::{draw_batch, group_by_kind, render, Render, Thing};
use cliport::train::contrastive::ClipTrainer;
use cliport::train::AdamWParams;
use indicatif::{ProgressBar, ProgressStyle};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::io::Write;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct PretrainClipArgs {
    /// Output folder: `clip.safetensors` (OpenAI key names), `clip.json` (its config), `log.jsonl`.
    #[arg(long)]
    out: PathBuf,
    /// CLIP size: `tiny` (the `tiny` model preset's CLIP) or `rn50`.
    #[arg(long, default_value = "tiny")]
    config: String,
    /// Input side of the renders fed to CLIP (a multiple of 32; default: the config's).
    #[arg(long)]
    resolution: Option<usize>,
    /// Updates (one batch each).
    #[arg(long, default_value_t = 300)]
    steps: u64,
    /// Pairs per batch (all of different classes, so no caption is a false negative).
    #[arg(long, default_value_t = 32)]
    batch: usize,
    /// Colours of one kind (block, bowl, a shape) drawn together into a batch: hard negatives
    /// that differ only in colour (1 = classes drawn independently).
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u64).range(1..))]
    per_kind: u64,
    /// AdamW learning rate.
    #[arg(long, default_value_t = 5e-4)]
    lr: f64,
    #[arg(long, default_value_t = 0.01)]
    weight_decay: f64,
    /// Training renders (rendered once, cycled through the classes).
    #[arg(long, default_value_t = 2000)]
    renders: usize,
    /// Held-out renders (other seeds: other poses, sizes, crops) for zero-shot retrieval.
    #[arg(long, default_value_t = 486)]
    eval_renders: usize,
    /// Measure retrieval every K steps (and at the end).
    #[arg(long, default_value_t = 100)]
    eval_every: u64,
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Add two-object scenes captioned with the tasks' instructions (a block beside a bowl:
    /// "put the red blocks in a green bowl"; two blocks: "pack all the red and blue blocks
    /// into the brown box"), grouped so a batch differs in the second colour.
    #[arg(long)]
    scenes: bool,
    /// Render at the model's input grid: a cell is N×N observation pixels, colour averaged
    /// (2 for the `fast` preset; 1 = full resolution).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..=4))]
    obs_stride: u64,
}

/// Seeds of held-out renders start here (training renders use 0..).
const EVAL_SEED_BASE: u64 = 1 << 40;

fn render_set(
    classes: &[Thing],
    n: usize,
    base: u64,
    (size, stride): (usize, usize),
    what: &str,
) -> Vec<Render> {
    let bar = ProgressBar::new(n as u64);
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar.set_message(format!("{what} renders"));
    let out = (0..n)
        .map(|i| {
            bar.inc(1);
            render(&classes[i % classes.len()], base + i as u64, size, stride)
        })
        .collect();
    bar.finish_and_clear();
    out
}

/// The classes that `keep` selects and the held-out renders of those classes (a retrieval
/// measured among them only).
fn subset(
    classes: &[Thing],
    held_out: &[Render],
    keep: impl Fn(&Thing) -> bool,
) -> (Vec<Thing>, Vec<Render>) {
    let kept: Vec<Thing> = classes.iter().filter(|c| keep(c)).cloned().collect();
    let renders = held_out
        .iter()
        .filter(|r| keep(&r.thing))
        .cloned()
        .collect();
    (kept, renders)
}

pub fn main(args: PretrainClipArgs) -> anyhow::Result<()> {
    let mut cfg = match args.config.as_str() {
        "tiny" => ClipConfig::tiny(),
        "rn50" => ClipConfig::rn50(),
        other => bail!("unknown --config `{other}`; known: tiny, rn50"),
    };
    if let Some(r) = args.resolution {
        cfg.image_resolution = r;
    }
    cfg.validate()
        .map_err(|e| anyhow::anyhow!("--resolution: {e}"))?;
    if cfg.image_resolution > 160 {
        bail!(
            "--resolution {} is wider than the 160-column observation",
            cfg.image_resolution
        );
    }
    if args.batch < 2 {
        bail!("--batch must be at least 2 (the loss contrasts pairs within a batch)");
    }
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create `{}`", args.out.display()))?;
    let size = cfg.image_resolution;
    let stride = args.obs_stride as usize;
    if size * stride > 160 {
        bail!(
            "--resolution {size} × --obs-stride {stride} is wider than the 160-column observation"
        );
    }
    let mut classes = Thing::all();
    if args.scenes {
        classes.extend(Thing::scenes());
    }
    let t0 = std::time::Instant::now();
    let train = render_set(&classes, args.renders, 0, (size, stride), "training");
    let held_out = render_set(
        &classes,
        args.eval_renders,
        EVAL_SEED_BASE,
        (size, stride),
        "held-out",
    );
    let (scene_classes, held_scenes) = subset(&classes, &held_out, Thing::is_scene);
    let (colour_objects, held_co) = subset(&classes, &held_out, |c| {
        matches!(c, Thing::Block { .. } | Thing::Bowl { .. })
    });
    eprintln!(
        "{} + {} renders of {} classes in {:.1} s",
        train.len(),
        held_out.len(),
        classes.len(),
        t0.elapsed().as_secs_f64()
    );

    let by_kind = group_by_kind(&train);
    let optim = AdamWParams {
        lr: args.lr,
        weight_decay: args.weight_decay,
        ..Default::default()
    };
    let mut trainer = ClipTrainer::new(cfg.clone(), args.seed, optim)?;
    eprintln!(
        "CLIP `{}` at {size}×{size}: {} trainable values",
        args.config,
        trainer.trainable_count()
    );
    let mut log = std::fs::File::create(args.out.join("log.jsonl"))?;
    let mut rng = ChaCha8Rng::seed_from_u64(args.seed);
    let eval = |t: &mut ClipTrainer,
                log: &mut std::fs::File,
                step: u64|
     -> anyhow::Result<(f64, f64)> {
        t.calibrate_batch_norms(&train, args.batch)?;
        let all = t.retrieval_accuracy(&held_out, &classes)?;
        let co = t.retrieval_accuracy(&held_co, &colour_objects)?;
        let mut line = serde_json::json!({"step": step, "retrieval_all": all, "classes_all": classes.len(),
            "retrieval_colour_x_object": co, "classes_colour_x_object": colour_objects.len(), "held_out": held_out.len()});
        if !scene_classes.is_empty() {
            let sc = t.retrieval_accuracy(&held_scenes, &scene_classes)?;
            line["retrieval_scenes"] = sc.into();
            line["classes_scenes"] = scene_classes.len().into();
            eprintln!(
                "step {step}: two-object scenes {sc:.3} of {} classes (chance {:.3})",
                scene_classes.len(),
                1.0 / scene_classes.len() as f64
            );
        }
        let slots = t.slot_cosines()?;
        let worst = slots
            .iter()
            .map(|s| s.max)
            .fold(f64::NEG_INFINITY, f64::max);
        eprintln!(
            "step {step}: slot rule (cosine of one-slot-apart instructions, max ≤ {}): {}",
            cliport::train::clip_slots::SLOT_RULE_MAX_COSINE,
            slots
                .iter()
                .map(|s| format!("{} mean {:.2} max {:.2}", s.slot, s.mean, s.max))
                .collect::<Vec<_>>()
                .join(", ")
        );
        line["slot_cosines"] = serde_json::to_value(&slots)?;
        line["slot_cosine_max"] = worst.into();
        writeln!(log, "{line}")?;
        Ok((all, co))
    };
    let (a0, c0) = eval(&mut trainer, &mut log, 0)?;
    eprintln!("step 0: zero-shot top-1 {a0:.3} of {} classes, {c0:.3} of {} colour×object classes (chance {:.3} / {:.3})",
        classes.len(), colour_objects.len(), 1.0 / classes.len() as f64, 1.0 / colour_objects.len() as f64);
    let bar = ProgressBar::new(args.steps);
    bar.set_style(
        ProgressStyle::with_template(
            "{bar:30} {pos}/{len} steps  {msg}  [{elapsed_precise}, eta {eta}]",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let t_train = std::time::Instant::now();
    while trainer.step() < args.steps {
        let batch = draw_batch(
            &by_kind,
            args.batch.min(classes.len()),
            args.per_kind as usize,
            &mut rng,
        );
        let captions: Vec<String> = batch
            .iter()
            .map(|r| {
                let c = r.thing.captions();
                c[rng.random_range(0..c.len())].clone()
            })
            .collect();
        let t = std::time::Instant::now();
        let (loss, scale) = trainer.train_step(&batch, &captions)?;
        let s = trainer.step();
        writeln!(
            log,
            "{}",
            serde_json::json!({"step": s, "loss": loss, "temperature_scale": scale, "step_s": t.elapsed().as_secs_f64()})
        )?;
        bar.set_position(s);
        bar.set_message(format!(
            "loss {loss:.3}, scale {scale:.1}, {:.2} s/step",
            t.elapsed().as_secs_f64()
        ));
        if s % args.eval_every.max(1) == 0 || s == args.steps {
            let (a, c) = eval(&mut trainer, &mut log, s)?;
            bar.println(format!("step {s}: loss {loss:.3}; zero-shot top-1 {a:.3} (all {} classes), {c:.3} (colour×object, {})", classes.len(), colour_objects.len()));
        }
    }
    bar.finish();
    let state = trainer.state()?.into_iter().collect();
    cliport::checkpoint::write_safetensors(
        &args.out.join("clip.safetensors"),
        &state,
        Default::default(),
    )?;
    cliport::atomic_file::atomic_write(
        &args.out.join("clip.json"),
        serde_json::to_string_pretty(&cfg)?.as_bytes(),
    )?;
    eprintln!(
        "{} steps in {:.1} s; wrote `{}`",
        args.steps,
        t_train.elapsed().as_secs_f64(),
        args.out.join("clip.safetensors").display()
    );
    Ok(())
}
