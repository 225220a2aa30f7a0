//! Training smoke tests: a few steps on a few oracle demos lower the loss, and a resumed run
//! continues exactly where the uninterrupted one would be. Tiny preset with 2 place rotations
//! (a step of the 36-rotation tiny model takes tens of seconds on 2 busy cores).

use cliport::data::{episode_file_name, write_episode, EpisodeData};
use cliport::episode::{run_episode_with, EpisodeOptions, Policy, StepRecord};
use cliport::model::ModelConfig;
use cliport::render::WorldView;
use cliport::tasks::{make_task_in, split_seeds, Split};
use cliport::train::{
    AdamWParams, ClipSource, DemoPool, DrawPlan, PickLabel, TrainSettings, Trainer,
};
use std::path::Path;

const TASK: &str = "put-block-in-bowl-seen-colors";

/// Writes `n` solved oracle episodes of TASK into `dir`.
fn write_demos(dir: &Path, n: usize) {
    let mut task = make_task_in(TASK, Split::Train).unwrap();
    let mut saved = 0;
    for seed in split_seeds(Split::Train, 4 * n, None) {
        let mut steps: Vec<StepRecord> = Vec::new();
        let r = run_episode_with(
            task.as_mut(),
            seed,
            Policy::Oracle,
            &EpisodeOptions::default(),
            &mut |s, _| steps.push(s.clone()),
        )
        .unwrap();
        if r.success {
            write_episode(
                &dir.join(episode_file_name(saved, seed)),
                &EpisodeData::from_run("train", steps, &r),
            )
            .unwrap();
            saved += 1;
            if saved == n {
                return;
            }
        }
    }
    panic!("the oracle solved fewer than {n} episodes");
}

/// `tmp/demos` holding `n` solved oracle episodes of TASK.
fn demo_dir(tmp: &Path, n: usize) -> std::path::PathBuf {
    let dir = tmp.join("demos");
    std::fs::create_dir_all(&dir).unwrap();
    write_demos(&dir, n);
    dir
}

fn settings(lr: f64, rotations: usize) -> TrainSettings {
    let mut model = ModelConfig::tiny();
    model.n_rotations = rotations;
    TrainSettings {
        model,
        optim: AdamWParams {
            lr,
            ..Default::default()
        },
        seed: 3,
        augment: true,
        clip: ClipSource::Random { seed: 1 },
        pick_label: PickLabel::OneHot,
        batch: 1,
        draw_seed: None,
    }
}

#[test]
fn a_few_steps_lower_the_loss_on_the_demos() {
    let tmp = tempfile::tempdir().unwrap();
    write_demos(tmp.path(), 2);
    let pool = DemoPool::open(&[tmp.path().to_path_buf()], None).unwrap();
    let s = settings(1e-4, 2);
    let mut trainer = Trainer::new(s.clone(), tmp.path()).unwrap();
    // Two fixed (unaugmented) samples; the loss is measured on them before and after.
    let samples: Vec<_> = (0..2)
        .map(|i| pool.draw(s.seed, i, s.model.n_rotations, false).unwrap())
        .collect();
    let total = |t: &mut Trainer| -> f32 {
        samples
            .iter()
            .map(|x| t.evaluate(std::slice::from_ref(x)).unwrap())
            .map(|st| st.pick_nll + st.place_nll)
            .sum()
    };
    let before = total(&mut trainer);
    for round in 0..2 {
        for x in &samples {
            let st = trainer.train_step(x).unwrap();
            assert!(st.loss.is_finite(), "round {round}: loss {}", st.loss);
        }
    }
    let after = total(&mut trainer);
    eprintln!("summed nll over 2 samples: {before:.3} → {after:.3}");
    assert!(
        after < 0.9 * before,
        "loss did not go down: {before} → {after}"
    );
    assert_eq!(trainer.step(), 4);
}

/// `n` demos in `tmp/demos`, the smoke settings, and a run that took one step and saved it as
/// `tmp/ckpt-1`: (pool, settings, trainer, checkpoint folder).
fn one_step_run(tmp: &Path, n: usize) -> (DemoPool, TrainSettings, Trainer, std::path::PathBuf) {
    let pool = DemoPool::open(&[demo_dir(tmp, n)], None).unwrap();
    let s = settings(1e-4, 2);
    let mut a = Trainer::new(s.clone(), tmp).unwrap();
    let first = pool
        .draw(s.seed, 0, s.model.n_rotations, s.augment)
        .unwrap();
    a.train_step(&first).unwrap();
    let ckpt = tmp.join("ckpt-1");
    a.save(&ckpt).unwrap();
    (pool, s, a, ckpt)
}

/// Every trained tensor of `a` and `b` within `tol` (max |Δ|; 0 = bit-equal).
fn assert_same_weights(a: &Trainer, b: &Trainer, tol: f32) {
    let (wa, wb) = (
        a.store().trained_state().unwrap(),
        b.store().trained_state().unwrap(),
    );
    assert_eq!(wa.len(), wb.len());
    for (k, ta) in &wa {
        let d = cliport::nn::compare::max_abs_diff(ta, &wb[k]).unwrap();
        assert!(d <= tol, "{k} differs by {d}");
    }
}

#[test]
fn resume_continues_like_an_uninterrupted_run() {
    let tmp = tempfile::tempdir().unwrap();
    let (pool, s, mut a, ckpt) = one_step_run(tmp.path(), 2);
    let draw = |step: u64| {
        pool.draw(s.seed, step, s.model.n_rotations, s.augment)
            .unwrap()
    };
    let cont = vec![a.train_step(&draw(a.step())).unwrap().loss];

    let mut b = Trainer::resume(&ckpt).unwrap();
    assert_eq!(b.step(), 1);
    let resumed = vec![b.train_step(&draw(b.step())).unwrap().loss];
    for (x, y) in cont.iter().zip(&resumed) {
        assert!(
            (x - y).abs() <= 1e-4 * x.abs().max(1e-12),
            "uninterrupted {cont:?} vs resumed {resumed:?}"
        );
    }
    assert_same_weights(&a, &b, 1e-5);
    // A missing checkpoint is an error, not a fresh start.
    assert!(Trainer::resume(&tmp.path().join("nope")).is_err());
}

/// `--resume --lr X`: the resumed run steps with the new rate (Adam's update is proportional
/// to it, with the moments it resumed) and its next checkpoints keep it.
#[test]
fn a_learning_rate_set_on_resume_scales_the_update_and_is_kept() {
    let tmp = tempfile::tempdir().unwrap();
    let (pool, s, a, ckpt) = one_step_run(tmp.path(), 1);
    let draw = |step: u64| {
        pool.draw(s.seed, step, s.model.n_rotations, s.augment)
            .unwrap()
    };
    let start = a.store().trained_state().unwrap();
    let delta = |lr: Option<f64>| {
        let mut t = Trainer::resume(&ckpt).unwrap();
        if let Some(lr) = lr {
            t.set_lr(lr);
        }
        t.train_step(&draw(1)).unwrap();
        let w = t.store().trained_state().unwrap();
        (t, w)
    };
    let (_, same) = delta(None);
    let (faster, ten) = delta(Some(1e-3));
    let key = start
        .keys()
        .find(|k| k.ends_with("weight") && k.contains("conv"))
        .expect("a conv weight")
        .clone();
    let d1 = (&same[&key] - &start[&key])
        .unwrap()
        .abs()
        .unwrap()
        .sum_all()
        .unwrap();
    let d10 = (&ten[&key] - &start[&key])
        .unwrap()
        .abs()
        .unwrap()
        .sum_all()
        .unwrap();
    let ratio = d10.to_scalar::<f32>().unwrap() / d1.to_scalar::<f32>().unwrap();
    assert!((ratio - 10.0).abs() < 0.05, "{key}: update ratio {ratio}");
    let next = tmp.path().join("ckpt-2");
    faster.save(&next).unwrap();
    assert_eq!(Trainer::resume(&next).unwrap().settings().optim.lr, 1e-3);
}

/// `--init-from CKPT`: a new run (step 0) starts from another run's trained weights, over
/// another frozen CLIP if asked; a checkpoint of another network is refused.
#[test]
fn a_run_can_start_from_another_runs_weights() {
    let tmp = tempfile::tempdir().unwrap();
    let (_, s, a, ckpt) = one_step_run(tmp.path(), 1);
    let mut other = s.clone();
    other.clip = ClipSource::Random { seed: 99 };
    let b = Trainer::init_from(other, tmp.path(), &ckpt).unwrap();
    assert_eq!(b.step(), 0);
    assert_same_weights(&a, &b, 0.0);
    let wa = a.store().trained_state().unwrap();
    let fresh = Trainer::new(s.clone(), tmp.path()).unwrap();
    let wf = fresh.store().trained_state().unwrap();
    assert!(wa
        .iter()
        .any(|(k, t)| cliport::nn::compare::max_abs_diff(t, &wf[k]).unwrap() > 0.0));
    let mut wider = s.clone();
    wider.model.n_rotations = 4;
    let err = Trainer::init_from(wider, tmp.path(), &ckpt).err().unwrap();
    assert!(err.to_string().contains("2 rotations"), "{err}");
}

/// A fine-tune (`--init-from`) draws new samples: its first records and augmentations differ
/// from its parent's first ones, while a resumed run keeps its own stream.
#[test]
fn a_run_started_from_another_draws_new_samples() {
    let tmp = tempfile::tempdir().unwrap();
    let (pool, s, parent, ckpt) = one_step_run(tmp.path(), 4);
    let child = Trainer::init_from(s.clone(), tmp.path(), &ckpt).unwrap();
    let fresh = Trainer::new(s.clone(), tmp.path()).unwrap();
    let (p, c, f) = (
        DrawPlan::continuing(&fresh),
        DrawPlan::continuing(&child),
        DrawPlan::continuing(&parent),
    );
    assert_eq!(c.first, 0, "the child starts its own count");
    assert_eq!(f.seed, p.seed, "the parent goes on with its own stream");
    assert_ne!(c.seed, p.seed, "the child draws from a stream of its own");
    let images = |plan: &DrawPlan| -> Vec<Vec<f32>> {
        (0..6)
            .map(|i| pool.draw(plan.seed, i, 2, true).unwrap().image)
            .collect()
    };
    let (ip, ic) = (images(&p), images(&c));
    for (i, (a, b)) in ip.iter().zip(&ic).enumerate() {
        assert_ne!(a, b, "sample {i} replays the parent's");
    }
    // The child's stream is saved with it: its resume draws as the child did.
    let dir = tmp.path().join("child-ckpt");
    child.save(&dir).unwrap();
    let resumed = Trainer::resume(&dir).unwrap();
    assert_eq!(DrawPlan::continuing(&resumed).seed, c.seed);
}

#[test]
fn bad_train_input_is_refused_before_the_run_folder_appears() {
    let tmp = tempfile::tempdir().unwrap();
    let demos = demo_dir(tmp.path(), 1);
    let run = |extra: &[&str]| {
        let out = tmp.path().join("run");
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_cliport"))
            .args(["train", "--data", demos.to_str().unwrap()])
            .args(["--out", out.to_str().unwrap()])
            .args(extra)
            .output()
            .unwrap();
        (
            o.status.success(),
            String::from_utf8_lossy(&o.stderr).to_string(),
            out.exists(),
        )
    };
    for (extra, says) in [
        (&["--preset", "huge"][..], "unknown --preset `huge`"),
        (&["--rotations", "0"][..], "--rotations must be at least 1"),
        (&["--lr", "0"][..], "--lr must be a positive number"),
        (
            &["--clip", "/no/such/clip.safetensors"][..],
            "cannot read --clip",
        ),
        (&["--resume"][..], "has no `latest` checkpoint"),
        (&["--batch", "0"][..], "--batch must be at least 1"),
        (&["--cache-gb=-1"][..], "--cache-gb must be"),
        (&["--batch", "100000"][..], "more than the"),
        (&["--max-memory-gb", "0"][..], "--max-memory-gb must be"),
    ] {
        let (ok, err, left) = run(extra);
        assert!(!ok && err.contains(says), "{extra:?}: {err}");
        assert!(!left, "{extra:?} left a run folder behind");
        let said = err.matches("No such file").count();
        assert!(said <= 1, "a cause said twice: {err}");
    }
}

/// The `fast` preset sees the observation 2× coarser: it trains on observation labels, exports
/// a folder whose `config.json` (not key detection: its keys equal `tiny`'s) rebuilds it, and
/// acts in observation pixels with full-size affordance maps.
#[test]
fn a_coarse_grid_preset_trains_exports_and_acts_in_observation_pixels() {
    use cliport::agent::{Agent, CliportAgent};
    use cliport::eval::{build_agent, AgentSpec};
    use cliport::model::stated_config;
    use cliport::vocab::{OBS_H, OBS_W};
    let tmp = tempfile::tempdir().unwrap();
    let pool = DemoPool::open(&[demo_dir(tmp.path(), 1)], None).unwrap();
    let mut s = settings(1e-4, 2);
    s.model = ModelConfig {
        n_rotations: 2,
        ..ModelConfig::fast()
    };
    let mut trainer = Trainer::new(s.clone(), &tmp.path().join("run")).unwrap();
    let sample = pool.draw(s.seed, 0, 2, true).unwrap();
    let st = trainer.train_step(&sample).unwrap();
    assert!(st.loss.is_finite() && st.pick_nll.is_finite());
    let ckpt = tmp.path().join("run/ckpt-1");
    trainer.save(&ckpt).unwrap();
    let bundle = tmp.path().join("bundle");
    cliport::train::export::export(&ckpt, &bundle, false).unwrap();
    let file = bundle.join("model.safetensors");
    let cfg = stated_config(&file)
        .unwrap()
        .expect("the folder states its config");
    assert_eq!(
        (cfg.obs_stride, cfg.n_rotations, cfg.in_shape),
        (2, 2, (160, 80))
    );
    // The library's own loader (the README's call) builds the stated network, not `tiny`.
    let mut agent = CliportAgent::load(&file, None).unwrap();
    assert_eq!(agent.model().config(), &cfg);
    let mut task = cliport::tasks::make_task_in(TASK, Split::Test).unwrap();
    let mut world = cliport::sim::World::new();
    task.reset(&mut world, 10001).unwrap();
    let obs = world.observe();
    let a = agent.act(&obs, &task.instruction()).unwrap();
    for p in [a.pick_px, a.place_px] {
        assert!(p.row < OBS_H && p.col < OBS_W, "{p:?}");
        assert_eq!(
            (p.row % 2, p.col % 2),
            (1, 1),
            "centre of a 2×2 block: {p:?}"
        );
    }
    assert!(a.rot.k < 2);
    let aff = agent.affordances().unwrap();
    assert_eq!(
        (aff.pick.len(), aff.place.len()),
        (OBS_H * OBS_W, OBS_H * OBS_W)
    );
    // The same folder through the commands' one constructor.
    let spec = AgentSpec::Cliport {
        weights: Some(bundle.clone()),
        checkpoint: None,
    };
    let mut built = build_agent(&spec).unwrap().expect("a learned agent");
    let b = built.act(&obs, &task.instruction()).unwrap();
    assert_eq!(
        (b.pick_px, b.place_px, b.rot),
        (a.pick_px, a.place_px, a.rot)
    );
    // The file alone, renamed and away from its config.json, states the same network.
    let alone = tmp.path().join("elsewhere");
    std::fs::create_dir_all(&alone).unwrap();
    let renamed = alone.join("policy.safetensors");
    std::fs::copy(&file, &renamed).unwrap();
    assert_eq!(stated_config(&renamed).unwrap().as_ref(), Some(&cfg));
    let spec_alone = AgentSpec::Cliport {
        weights: None,
        checkpoint: Some(renamed),
    };
    let c = build_agent(&spec_alone)
        .unwrap()
        .expect("a learned agent")
        .act(&obs, &task.instruction())
        .unwrap();
    assert_eq!(
        (c.pick_px, c.place_px, c.rot),
        (a.pick_px, a.place_px, a.rot)
    );
    // A broken config.json is an error naming it, not a silent fallback.
    std::fs::write(bundle.join("config.json"), "{").unwrap();
    assert!(build_agent(&spec).is_err());
}

#[test]
fn export_averages_checkpoints_of_one_network_and_refuses_others() {
    let tmp = tempfile::tempdir().unwrap();
    let (pool, s, mut a, first) = one_step_run(tmp.path(), 1);
    let next = pool
        .draw(s.seed, 1, s.model.n_rotations, s.augment)
        .unwrap();
    a.train_step(&next).unwrap();
    let second = tmp.path().join("ckpt-2");
    a.save(&second).unwrap();
    let read = |dir: &Path| {
        candle_core::safetensors::load(dir.join("model.safetensors"), &candle_core::Device::Cpu)
            .unwrap()
    };
    let one = tmp.path().join("one");
    let two = tmp.path().join("two");
    let avg = tmp.path().join("avg");
    cliport::train::export::export(&first, &one, false).unwrap();
    cliport::train::export::export(&second, &two, false).unwrap();
    let r = cliport::train::export::export_average(&[&first, &second], &avg, false).unwrap();
    assert_eq!(r.step, 2);
    let (m1, m2, ma) = (read(&one), read(&two), read(&avg));
    assert_eq!(ma.len(), m1.len());
    let mut moved = 0;
    for (k, t) in &ma {
        let mean = ((&m1[k] + &m2[k]).unwrap() / 2.0).unwrap();
        let d = cliport::nn::compare::max_abs_diff(t, &mean).unwrap();
        assert!(d <= 1e-6, "{k}: {d}");
        let step = cliport::nn::compare::max_abs_diff(&m1[k], &m2[k]).unwrap();
        if step > 1e-4 {
            // The mean sits half a step from either checkpoint.
            moved += 1;
            let to_first = cliport::nn::compare::max_abs_diff(t, &m1[k]).unwrap();
            assert!(
                to_first >= step / 4.0,
                "{k}: not the mean ({to_first} of {step})"
            );
        }
    }
    assert!(moved > 0, "the second step changed no weight");
    // Another network (other rotation count) cannot be averaged in.
    let other_dir = tmp.path().join("other");
    let mut s3 = s.clone();
    s3.model.n_rotations = 3;
    let b = Trainer::new(s3, &other_dir).unwrap();
    let other = other_dir.join("ckpt-0");
    b.save(&other).unwrap();
    let err =
        cliport::train::export::export_average(&[&first, &other], &tmp.path().join("bad"), false)
            .unwrap_err();
    assert!(err.to_string().contains("another network"), "{err}");
    assert!(
        !tmp.path().join("bad").exists(),
        "nothing written on refusal"
    );
}

/// `export --f16 --check-agreement`: reports the agreement it measured, writes the checked f16
/// weights when the rate passes `--min-agreement`, and writes nothing when it does not.
#[test]
fn f16_export_is_written_only_when_its_actions_agree() {
    let tmp = tempfile::tempdir().unwrap();
    let (_, _, _, ckpt) = one_step_run(tmp.path(), 1);
    let export = |out: &Path, extra: &[&str]| {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_cliport"))
            .args([
                "--threads",
                "1",
                "export",
                "--checkpoint",
                ckpt.to_str().unwrap(),
            ])
            .args(["--out", out.to_str().unwrap(), "--f16"])
            .args(["--check-task", TASK])
            .args(extra)
            .output()
            .unwrap();
        (
            o.status.success(),
            String::from_utf8_lossy(&o.stderr).to_string(),
        )
    };
    let passed = tmp.path().join("passed");
    let (ok, err) = export(&passed, &["--check-agreement", "1", "--min-agreement", "0"]);
    assert!(ok, "{err}");
    // "… same pick P %, same place Q %, both B %"
    let both: f64 = err
        .split("both ")
        .nth(1)
        .and_then(|s| s.split(" %").next())
        .and_then(|s| s.trim().parse().ok())
        .unwrap_or_else(|| panic!("no agreement in: {err}"));
    let weights =
        candle_core::safetensors::load(passed.join("model.safetensors"), &candle_core::Device::Cpu)
            .unwrap();
    assert!(weights
        .values()
        .all(|t| t.dtype() != candle_core::DType::F32));
    assert!(passed.join("config.json").is_file());
    // Asking for full agreement passes exactly when the measured rate is 100 %.
    let strict = tmp.path().join("strict");
    let (ok, err) = export(&strict, &["--check-agreement", "1", "--min-agreement", "1"]);
    assert_eq!(ok, both >= 100.0, "{both} %: {err}");
    assert_eq!(strict.exists(), ok, "a refused export left files");
    let (ok, err) = export(&tmp.path().join("none"), &["--check-agreement", "0"]);
    assert!(!ok && err.contains("at least 1 episode"), "{err}");
    assert!(!tmp.path().join("none").exists());
}

/// `--batch 4` is the mean of four `--batch 1` updates: its gradient equals the mean of the
/// four single-sample gradients, in both BatchNorm modes (running statistics, and batch
/// statistics, which a batch computes per sample).
#[test]
fn a_batch_gradient_is_the_mean_of_single_sample_gradients() {
    use cliport::model::BnMode;
    let tmp = tempfile::tempdir().unwrap();
    write_demos(tmp.path(), 2);
    let pool = DemoPool::open(&[tmp.path().to_path_buf()], None).unwrap();
    let s = settings(1e-4, 2);
    let samples: Vec<_> = (0..4)
        .map(|i| pool.draw(s.seed, i, s.model.n_rotations, true).unwrap())
        .collect();
    for bn in [BnMode::Running, BnMode::Batch] {
        let mut t = Trainer::new(s.clone(), tmp.path()).unwrap();
        t.set_bn_mode(bn);
        let batch = t.gradients(&samples).unwrap();
        let singles: Vec<_> = samples
            .iter()
            .map(|x| t.gradients(std::slice::from_ref(x)).unwrap())
            .collect();
        assert!(batch.len() > 100, "{} gradients", batch.len());
        // (tensor, max|Δ|, max|mean of singles|)
        let mut rows = Vec::new();
        for (name, g) in &batch {
            let mut mean = singles[0][name].zeros_like().unwrap();
            for one in &singles {
                mean = (mean + &one[name]).unwrap();
            }
            let mean = (mean / 4.0).unwrap();
            let scale = cliport::nn::compare::max_abs(&mean).unwrap();
            let d = cliport::nn::compare::max_abs_diff(g, &mean).unwrap();
            rows.push((name.clone(), d, scale));
        }
        // The whole gradient within 1e-5 relative; and every tensor whose gradient is not
        // vanishing (≥ 1e-3 of the largest: below that, cancellation leaves float noise)
        // within 1e-5 of its own scale.
        let global = rows.iter().map(|r| r.2).fold(0f32, f32::max);
        let worst_d = rows.iter().map(|r| r.1).fold(0f32, f32::max);
        assert!(
            global > 0.0 && worst_d <= 1e-5 * global,
            "{bn:?}: {worst_d} vs {global}"
        );
        let mut worst = 0f32;
        let mut checked = 0;
        for (name, d, scale) in &rows {
            if *scale >= 1e-3 * global {
                checked += 1;
                worst = worst.max(d / scale);
                assert!(
                    *d <= 1e-5 * scale,
                    "{bn:?} {name}: max|Δ| {d} vs max|mean| {scale}"
                );
            }
        }
        eprintln!(
            "{bn:?}: whole gradient {:.2e} relative; {checked} of {} tensors at ≥ 1e-3 of the largest, worst {worst:.2e}",
            worst_d / global,
            rows.len()
        );
        // The samples differ, so the single gradients differ (the comparison can fail).
        // (The tensor with the largest gradient: some tensors get none from some samples.)
        let name = &rows.iter().max_by(|a, b| a.2.total_cmp(&b.2)).unwrap().0;
        let d = cliport::nn::compare::max_abs_diff(&singles[0][name], &singles[1][name]);
        assert!(
            d.unwrap() > 0.0,
            "{name}: samples 0 and 1 give the same gradient"
        );
    }
}

/// A batch split across two threads (one shard each, gradients summed) has the gradient of
/// one pass over the batch within 1e-5 relative, and its update counts every sample.
#[test]
fn a_sharded_batch_has_the_gradient_of_a_single_pass() {
    use cliport::threads::with_kernel_threads;
    let tmp = tempfile::tempdir().unwrap();
    write_demos(tmp.path(), 2);
    let pool = DemoPool::open(&[tmp.path().to_path_buf()], None).unwrap();
    let s = settings(1e-4, 2);
    let samples: Vec<_> = (0..4)
        .map(|i| pool.draw(s.seed, i, s.model.n_rotations, true).unwrap())
        .collect();
    let mut t = Trainer::new(s.clone(), tmp.path()).unwrap();
    let single = with_kernel_threads(1, || t.gradients(&samples).unwrap());
    let sharded = with_kernel_threads(2, || t.gradients(&samples).unwrap());
    let half = with_kernel_threads(1, || t.gradients(&samples[..2]).unwrap());
    assert_eq!(single.len(), sharded.len());
    let global = single
        .values()
        .map(|g| cliport::nn::compare::max_abs(g).unwrap())
        .fold(0f32, f32::max);
    let worst = single
        .iter()
        .map(|(k, g)| cliport::nn::compare::max_abs_diff(g, &sharded[k]).unwrap())
        .fold(0f32, f32::max);
    assert!(
        global > 0.0 && worst <= 1e-5 * global,
        "{worst} vs {global}"
    );
    // A shard alone is not the batch (the comparison can fail).
    let off = single
        .iter()
        .map(|(k, g)| cliport::nn::compare::max_abs_diff(g, &half[k]).unwrap())
        .fold(0f32, f32::max);
    assert!(
        off > 1e-3 * global,
        "half the batch gives the same gradient"
    );
    let a = with_kernel_threads(2, || t.train_batch(&samples).unwrap());
    assert!(a.loss.is_finite());
    assert_eq!((t.step(), t.samples(), a.batch), (1, 4, 4));
}

/// The CI smoke test of batched training: updates of two samples each lower the loss on them,
/// with the one-hot and with the soft pick label (whose episode files store the pick masks).
#[test]
fn batches_of_two_lower_the_loss_with_either_pick_label() {
    let tmp = tempfile::tempdir().unwrap();
    write_demos(tmp.path(), 2);
    let pool = DemoPool::open(&[tmp.path().to_path_buf()], None).unwrap();
    pool.check_soft_labels().unwrap();
    for label in [PickLabel::OneHot, PickLabel::Soft] {
        let mut s = settings(1e-4, 2);
        s.batch = 2;
        s.pick_label = label;
        let mut trainer = Trainer::new(s.clone(), tmp.path()).unwrap();
        let batch: Vec<_> = (0..2)
            .map(|i| pool.draw(s.seed, i, s.model.n_rotations, false).unwrap())
            .collect();
        for b in &batch {
            let cells = b.pick_cells.as_ref().expect("pick cells in fresh demos");
            let k = (b.pick.row * cliport::vocab::OBS_W + b.pick.col) as u32;
            assert!(
                cells.len() > 1 && cells.contains(&k),
                "{label:?}: {} cells",
                cells.len()
            );
        }
        let nll = |t: &mut Trainer| {
            let st = t.evaluate(&batch).unwrap();
            st.pick_nll + st.place_nll
        };
        let before = nll(&mut trainer);
        for _ in 0..4 {
            let st = trainer.train_batch(&batch).unwrap();
            assert_eq!(st.batch, 2);
            assert!(st.loss.is_finite());
        }
        let after = nll(&mut trainer);
        eprintln!("{label:?}: mean nll of the batch {before:.3} → {after:.3}");
        assert!(after < 0.9 * before, "{label:?}: {before} → {after}");
        assert_eq!((trainer.step(), trainer.samples()), (4, 8));
    }
}

/// `--pick-label soft` on episode files written before pick masks were stored: one clear
/// error naming the file, and no run folder.
#[test]
fn a_soft_label_on_files_without_masks_is_refused_naming_the_file() {
    let tmp = tempfile::tempdir().unwrap();
    let demos = tmp.path().join("old");
    std::fs::create_dir_all(&demos).unwrap();
    write_demos(&demos, 1);
    let file = std::fs::read_dir(&demos)
        .unwrap()
        .next()
        .unwrap()
        .unwrap()
        .path();
    let mut ep = cliport::data::read_episode(&file).unwrap();
    ep.pick_cells = None;
    write_episode(&file, &ep).unwrap();
    let out = tmp.path().join("run");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_cliport"))
        .args([
            "train",
            "--preset",
            "tiny",
            "--rotations",
            "2",
            "--pick-label",
            "soft",
        ])
        .args([
            "--data",
            demos.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success());
    let name = file.file_name().unwrap().to_str().unwrap();
    assert!(err.contains(name) && err.contains("no pick masks"), "{err}");
    assert!(!out.exists(), "a run folder was left behind");
}

/// Resuming with another `--batch` or `--pick-label` is allowed and recorded in log.jsonl;
/// the resumed steps train on the new batch, drawing the samples after those already seen.
#[test]
fn a_batch_change_on_resume_is_recorded_in_the_log() {
    let tmp = tempfile::tempdir().unwrap();
    let demos = demo_dir(tmp.path(), 1);
    let out = tmp.path().join("run");
    let train = |extra: &[&str]| {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_cliport"))
            .args([
                "train",
                "--preset",
                "tiny",
                "--rotations",
                "2",
                "--val-episodes",
                "0",
            ])
            .args(["--save-every", "1", "--data", demos.to_str().unwrap()])
            .args(["--out", out.to_str().unwrap()])
            .args(extra)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    };
    train(&["--steps", "1"]);
    train(&[
        "--steps",
        "2",
        "--resume",
        "--batch",
        "2",
        "--pick-label",
        "soft",
    ]);
    let log = std::fs::read_to_string(out.join("log.jsonl")).unwrap();
    let lines: Vec<serde_json::Value> = log
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    let changes: Vec<&str> = lines
        .iter()
        .filter(|v| v["event"] == "resume")
        .map(|v| v["change"].as_str().unwrap())
        .collect();
    assert_eq!(
        changes,
        ["batch 1 → 2", "pick label OneHot → Soft"],
        "{log}"
    );
    let last = lines
        .iter()
        .rev()
        .find(|v| v.get("seconds").is_some())
        .unwrap();
    assert_eq!(
        (last["step"].as_u64(), last["batch"].as_u64()),
        (Some(2), Some(2))
    );
    let state: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("ckpt-0000002/state.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(state["samples"].as_u64(), Some(3));
    assert_eq!(state["settings"]["batch"].as_u64(), Some(2));
}

/// A concatenation's untracked argument gets no gradient (the patched candle skips it);
/// the tracked one gets its part.
#[test]
fn an_untracked_part_of_a_concatenation_gets_no_gradient() {
    use candle_core::{Device, Tensor, Var};
    let dev = Device::Cpu;
    let u = Tensor::from_slice(&[3.0f32, 4.0], 2, &dev).unwrap();
    let x = Var::from_slice(&[1.0f32, 2.0], 2, &dev).unwrap();
    let c = Tensor::from_slice(&[0.5f32, -1.0, 2.0, 0.25], 4, &dev).unwrap();
    let z = Tensor::cat(&[&u, x.as_tensor()], 0).unwrap();
    let grads = (z * c).unwrap().sum_all().unwrap().backward().unwrap();
    assert!(grads.get(&u).is_none());
    let gx = grads.get(&x).unwrap().to_vec1::<f32>().unwrap();
    assert_eq!(gx, vec![2.0, 0.25]);
}

/// candle's backward pass, as patched in `vendor/candle-core` (the first gradient reaching a
/// node is stored, not added into zeros): gradients through fan-in, addition, subtraction,
/// negation, products, a broadcast, a narrow and a concatenation equal their closed form.
#[test]
fn accumulated_gradients_match_the_closed_form() {
    use candle_core::{Device, Tensor, Var};
    let dev = Device::Cpu;
    let (xs, ys, cs) = (
        [0.5f32, -1.25, 2.0],
        [1.5f32, 0.75, -0.5],
        [0.3f32, -0.7, 1.1, 0.9, -0.2],
    );
    let x = Var::from_slice(&xs, 3, &dev).unwrap();
    let y = Var::from_slice(&ys, 3, &dev).unwrap();
    let k = Var::from_slice(&[0.25f32], 1, &dev).unwrap();
    let c = Tensor::from_slice(&cs, 5, &dev).unwrap();
    // w = x + x·y + (−y) − y: x reaches w twice, y three times (one of them negated twice).
    let w = ((x.as_tensor() + (x.as_tensor() * y.as_tensor()).unwrap()).unwrap()
        + y.as_tensor().neg().unwrap())
    .unwrap();
    let w = (w - y.as_tensor()).unwrap();
    let z = Tensor::cat(&[&w, &x.as_tensor().narrow(0, 0, 2).unwrap()], 0).unwrap();
    let loss = ((z * &c).unwrap().sum_all().unwrap()
        + x.as_tensor()
            .broadcast_mul(k.as_tensor())
            .unwrap()
            .sum_all()
            .unwrap())
    .unwrap();
    let grads = loss.backward().unwrap();
    let got = |v: &Var| grads.get(v).unwrap().to_vec1::<f32>().unwrap();
    let gx: Vec<f32> = (0..3)
        .map(|i| cs[i] * (1.0 + ys[i]) + if i < 2 { cs[3 + i] } else { 0.0 } + 0.25)
        .collect();
    let gy: Vec<f32> = (0..3).map(|i| cs[i] * (xs[i] - 2.0)).collect();
    let gk = vec![xs.iter().sum::<f32>()];
    for (name, got, want) in [("x", got(&x), gx), ("y", got(&y), gy), ("k", got(&k), gk)] {
        for (g, w) in got.iter().zip(&want) {
            assert!((g - w).abs() <= 1e-6, "d/d{name}: {got:?}, want {want:?}");
        }
    }
}

/// The fused training network (one op with its own backward per convolution, BatchNorm,
/// fusion and resize) against the same network as candle's op-by-op graph
/// (`nn::with_op_by_op`), at the small presets' real shapes with their 1–8-channel layers:
/// the loss, and every trainable tensor's gradient, within 1e-4 relative. The FFT correlation
/// is one op in both (its own gradient test is in `nn::ops::correlation`).
#[test]
fn the_fused_network_has_the_op_by_op_loss_and_gradients() {
    use cliport::nn::with_op_by_op;
    use cliport::threads::with_kernel_threads;
    let tmp = tempfile::tempdir().unwrap();
    write_demos(tmp.path(), 2);
    let pool = DemoPool::open(&[tmp.path().to_path_buf()], None).unwrap();
    for model in [ModelConfig::fast(), ModelConfig::fast8()] {
        let mut s = settings(1e-4, 4);
        s.model = ModelConfig {
            n_rotations: 4,
            ..model
        };
        let samples: Vec<_> = (0..2)
            .map(|i| pool.draw(s.seed, i, s.model.n_rotations, true).unwrap())
            .collect();
        let mut t = Trainer::new(s.clone(), tmp.path()).unwrap();
        // Away from the kinks: with the initial zero biases, whole regions behind a dead unit
        // sit exactly at a ReLU's 0, where the two graphs' float rounding picks different
        // sides (a central difference there matches neither). Small seeded biases move every
        // such region off the kink.
        for (k, var) in t.store().vars() {
            if k.ends_with(".bias") {
                let n = var.as_tensor().elem_count();
                let v: Vec<f32> = (0..n)
                    .map(|i| 0.05 * ((i as f32 * 12.9898 + k.len() as f32 * 78.233).sin()))
                    .collect();
                var.set(
                    &candle_core::Tensor::from_vec(
                        v,
                        var.as_tensor().dims(),
                        &candle_core::Device::Cpu,
                    )
                    .unwrap(),
                )
                .unwrap();
            }
        }
        let ((fused, lf), (graph, lg)) = with_kernel_threads(1, || {
            let a = (
                t.gradients(&samples).unwrap(),
                t.evaluate(&samples).unwrap().loss,
            );
            let b = with_op_by_op(|| {
                (
                    t.gradients(&samples).unwrap(),
                    t.evaluate(&samples).unwrap().loss,
                )
            });
            (a, b)
        });
        let name = &s.model.name;
        assert!(
            ((lf - lg) / lg).abs() <= 1e-4,
            "{name}: loss {lf} fused, {lg} op by op"
        );
        assert_eq!(
            fused.len(),
            graph.len(),
            "{name}: gradients of other tensors"
        );
        assert!(fused.len() > 100, "{name}: {} gradients", fused.len());
        let global = graph
            .values()
            .map(|g| cliport::nn::compare::max_abs(g).unwrap())
            .fold(0f32, f32::max);
        assert!(global > 0.0, "{name}: no gradient at all");
        let (mut worst, mut worst_name) = (0f32, String::new());
        let mut rows: Vec<(f32, f32, f32, String)> = Vec::new();
        for (k, g) in &graph {
            let ours = fused
                .get(k)
                .unwrap_or_else(|| panic!("{name}: no fused ∂{k}"));
            let scale = cliport::nn::compare::max_abs(g).unwrap();
            let d = cliport::nn::compare::max_abs_diff(ours, g).unwrap();
            // Relative to the tensor's own gradient where that is at least 1 % of the largest.
            // Smaller ones are held to 1e-6 of the largest: they are float32 sums with much
            // cancellation (the first spatial layers of `fast8`: ~1e-4 of the largest, with
            // differences of ~2e-7 of it), or have a true gradient of 0 (the pick head's bias:
            // the softmax ignores a shift; both sides hold noise of ~2e-8 of the largest).
            let rel = d / scale.max(1e-2 * global);
            rows.push((rel, d, scale, k.clone()));
            if rel > worst {
                (worst, worst_name) = (rel, k.clone());
            }
        }
        rows.sort_by(|a, b| b.0.total_cmp(&a.0));
        for r in rows.iter().take(8) {
            eprintln!(
                "  {}: rel {:.2e}, max|Δ| {:.2e}, max|∂| {:.2e} (largest {global:.2e})",
                r.3, r.0, r.1, r.2
            );
        }
        eprintln!(
            "{name}: loss {lf} / {lg}; worst gradient {worst:.2e} relative ({worst_name}), {} tensors",
            graph.len()
        );
        assert!(worst <= 1e-4, "{name}: ∂{worst_name} {worst:.2e} relative");
    }
}
