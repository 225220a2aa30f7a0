//! Kill tests: `demos`, `train --save-every 1`, `eval --out` and `export` are killed with
//! SIGKILL at seeded random moments, several times each. After every kill nothing partial or
//! corrupt may lie where a reader would take it; then the rerun (or `--resume`) must finish and
//! give what an uninterrupted run gives: byte-equal episode files and exports, the same eval
//! report, and a training log that continues at the right step with the same losses.
//!
//! Runs are tiny (a few episodes, 3 steps of the tiny preset at 2 rotations) so that the file
//! takes a few minutes on 2 busy cores.

mod support;

use cliport::data::read_episode;
use std::path::Path;
use support::{
    cliport, demos_for_training, files_under, is_writer_temp, kill_repeatedly, run_ok, tiny_train,
};

const KILLS: usize = 4;

/// One test at a time: each kill moment is a fraction of an uninterrupted run's time, which
/// only holds while no other test competes for the cores.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

/// The files a reader would take: everything except the writer's temporaries.
fn readable_files(dir: &Path) -> Vec<std::path::PathBuf> {
    files_under(dir)
        .into_iter()
        .filter(|p| !is_writer_temp(p))
        .collect()
}

/// Each file of `dir` a reader would take equals the reference run's file of that name.
fn assert_prefix_of_reference(dir: &Path, reference: &Path, what: &str) {
    for rel in readable_files(dir) {
        let (got, want) = (
            std::fs::read(dir.join(&rel)).unwrap(),
            std::fs::read(reference.join(&rel)),
        );
        let Ok(want) = want else {
            panic!(
                "{what}: {} is not a file of the uninterrupted run",
                rel.display()
            );
        };
        assert!(
            got == want,
            "{what}: {} differs from the uninterrupted run's ({} against {} bytes): a partial or corrupt file",
            rel.display(),
            got.len(),
            want.len()
        );
    }
}

fn assert_same_files(dir: &Path, reference: &Path, what: &str) {
    assert_eq!(
        readable_files(dir),
        readable_files(reference),
        "{what}: different files"
    );
    assert_prefix_of_reference(dir, reference, what);
}

#[test]
fn killed_demos_leave_whole_episodes_and_the_rerun_is_byte_equal() {
    let _serial = serial();
    let tmp = tempfile::tempdir().unwrap();
    let args = |out: &Path| {
        let out = out.to_str().unwrap().to_string();
        move || {
            let mut c = cliport(&[
                "demos",
                "--task",
                "packing-boxes-pairs-seen-colors",
                "--split",
                "train",
                "--n",
                "6",
                "--out",
            ]);
            c.arg(&out);
            c
        }
    };
    let reference = tmp.path().join("reference");
    let span = run_ok(&mut args(&reference)());
    let out = tmp.path().join("killed");
    let killed = kill_repeatedly(
        19,
        KILLS,
        span,
        (0.1, 0.95),
        args(&out),
        || drop(std::fs::remove_dir_all(&out)),
        |at| {
            for rel in readable_files(&out) {
                read_episode(&out.join(&rel))
                    .unwrap_or_else(|e| panic!("after a kill at {at:?}: {e}"));
            }
            assert_prefix_of_reference(&out, &reference, "demos after a kill");
        },
    );
    assert!(
        killed >= KILLS / 2,
        "only {killed} of {KILLS} runs were killed"
    );
    eprintln!("demos: {killed} of {KILLS} runs killed (uninterrupted: {span:?})");
    run_ok(&mut args(&out)());
    assert_same_files(&out, &reference, "demos rerun");
}

#[test]
fn killed_eval_resumes_to_the_same_report() {
    let _serial = serial();
    let tmp = tempfile::tempdir().unwrap();
    let args = |dir: &Path| {
        let (out, json) = (dir.join("store"), dir.join("report.json"));
        let (out, json) = (
            out.to_str().unwrap().to_string(),
            json.to_str().unwrap().to_string(),
        );
        move || {
            let mut c = cliport(&[
                "eval",
                "--agent",
                "oracle",
                "--task",
                "put-block-in-bowl-seen-colors,packing-shapes",
                "--episodes",
                "12",
                "--split",
                "val",
            ]);
            c.args(["--out", &out, "--json", &json]);
            c
        }
    };
    let reference = tmp.path().join("reference");
    let span = run_ok(&mut args(&reference)());
    let dir = tmp.path().join("killed");
    let killed = kill_repeatedly(
        1919,
        KILLS,
        span,
        (0.1, 0.95),
        args(&dir),
        || drop(std::fs::remove_dir_all(&dir)),
        |at| {
            for rel in readable_files(&dir) {
                let text = std::fs::read_to_string(dir.join(&rel)).unwrap();
                serde_json::from_str::<serde_json::Value>(&text).unwrap_or_else(|e| {
                    panic!(
                        "after a kill at {at:?}, {} is not whole JSON: {e}",
                        rel.display()
                    )
                });
            }
            assert_prefix_of_reference(&dir.join("store"), &reference.join("store"), "eval store");
        },
    );
    assert!(
        killed >= KILLS / 2,
        "only {killed} of {KILLS} runs were killed"
    );
    eprintln!("eval: {killed} of {KILLS} runs killed (uninterrupted: {span:?})");
    run_ok(&mut args(&dir)());
    let report = |d: &Path| -> serde_json::Value {
        serde_json::from_slice(&std::fs::read(d.join("report.json")).unwrap()).unwrap()
    };
    let (got, want) = (report(&dir), report(&reference));
    assert_eq!(got["summary"], want["summary"]);
    assert_eq!(got["episodes"], want["episodes"]);
    assert_same_files(&dir.join("store"), &reference.join("store"), "eval store");
}

fn train(demos: &Path, out: &Path, resume: bool) -> std::process::Command {
    let mut c = tiny_train(demos, out, 3);
    if resume {
        c.arg("--resume");
    }
    c
}

/// The training steps of a log (step, loss, pick nll, place nll), in order.
fn log_steps(run: &Path) -> Vec<(u64, f64, f64, f64)> {
    let text = std::fs::read_to_string(run.join("log.jsonl")).unwrap();
    text.lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap())
        .filter(|v| v.get("seconds").is_some())
        .map(|v| {
            let f = |k: &str| v[k].as_f64().unwrap();
            (
                v["step"].as_u64().unwrap(),
                f("loss"),
                f("pick_nll"),
                f("place_nll"),
            )
        })
        .collect()
}

/// Every `ckpt-*` folder a reader would take (and `latest`'s target) is whole.
fn assert_checkpoints_whole(run: &Path, at: std::time::Duration) {
    let Ok(entries) = std::fs::read_dir(run) else {
        return;
    };
    for e in entries.flatten() {
        let name = e.file_name().to_string_lossy().to_string();
        if name.starts_with("ckpt-") && !name.contains("tmp") && e.path().is_dir() {
            let step = cliport::train::trainer::checkpoint_step(&e.path())
                .unwrap_or_else(|err| panic!("after a kill at {at:?}, {name}: {err}"));
            assert_eq!(format!("ckpt-{step:07}"), name);
            // A folder a reader would take holds every file of a checkpoint, each whole.
            for f in [
                cliport::bundle::CHECKPOINT_MODEL,
                cliport::bundle::CHECKPOINT_OPTIMIZER,
            ] {
                let p = e.path().join(f);
                assert!(
                    p.is_file(),
                    "after a kill at {at:?}, {name} has no {f}: a partial checkpoint"
                );
                cliport::checkpoint::read_safetensors(&p)
                    .unwrap_or_else(|err| panic!("after a kill at {at:?}: {err}"));
            }
        }
    }
    if let Ok(latest) = std::fs::read_to_string(run.join("latest")) {
        let dir = run.join(latest.trim());
        cliport::train::trainer::checkpoint_step(&dir).unwrap_or_else(|err| {
            panic!("after a kill at {at:?}, latest → {}: {err}", dir.display())
        });
    }
}

#[test]
fn killed_training_resumes_and_its_log_continues_at_the_right_step() {
    let _serial = serial();
    let tmp = tempfile::tempdir().unwrap();
    let demos = tmp.path().join("demos");
    demos_for_training(&demos);
    let reference = tmp.path().join("reference");
    let span = run_ok(&mut train(&demos, &reference, false));
    let want = log_steps(&reference);
    assert_eq!(want.iter().map(|s| s.0).collect::<Vec<_>>(), [1, 2, 3]);

    let run = tmp.path().join("killed");
    // Checkpoint writes are a small part of a short run: kill it more often.
    let kills = 2 * KILLS;
    let killed = kill_repeatedly(
        191919,
        kills,
        span,
        (0.1, 0.95),
        || train(&demos, &run, run.join("latest").exists()),
        || drop(std::fs::remove_dir_all(&run)),
        |at| assert_checkpoints_whole(&run, at),
    );
    assert!(
        killed >= kills / 2,
        "only {killed} of {kills} runs were killed"
    );
    eprintln!("train: {killed} of {kills} runs killed (uninterrupted: {span:?})");
    let resume = run.join("latest").exists();
    run_ok(&mut train(&demos, &run, resume));
    let got = log_steps(&run);
    assert_eq!(
        got.iter().map(|s| s.0).collect::<Vec<_>>(),
        [1, 2, 3],
        "the log must hold each step once, in order"
    );
    for (g, w) in got.iter().zip(&want) {
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-5 * (1.0 + b.abs());
        assert!(
            close(g.1, w.1) && close(g.2, w.2) && close(g.3, w.3),
            "step {}: {g:?} after kills against {w:?} uninterrupted",
            g.0
        );
    }
    let state = |r: &Path| std::fs::read_to_string(r.join("ckpt-0000003/state.json")).unwrap();
    assert_eq!(state(&run), state(&reference));

    // export of the finished run, killed too: the weights folder is whole or absent.
    let ckpt = run.join("ckpt-0000003");
    let export = |out: &Path| {
        let mut c = cliport(&["export", "--checkpoint", ckpt.to_str().unwrap()]);
        c.args(["--out", out.to_str().unwrap()]);
        c
    };
    let ref_out = tmp.path().join("export-reference");
    let span = run_ok(&mut export(&ref_out));
    let out = tmp.path().join("export-killed");
    let killed = kill_repeatedly(
        19191919,
        KILLS,
        span,
        (0.05, 0.95),
        || export(&out),
        || drop(std::fs::remove_dir_all(&out)),
        |at| {
            let model = out.join("model.safetensors");
            if model.exists() {
                cliport::checkpoint::read_safetensors(&model)
                    .unwrap_or_else(|err| panic!("export killed at {at:?}: {err}"));
            }
            assert_prefix_of_reference(&out, &ref_out, "export after a kill");
        },
    );
    eprintln!("export: {killed} of {KILLS} runs killed (uninterrupted: {span:?})");
    run_ok(&mut export(&out));
    assert_same_files(&out, &ref_out, "export rerun");
}
