//! The task-side commands end to end: `cliport run`, `cliport demos`, `cliport bench`.

use std::process::Command;

fn cliport(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_cliport"))
        .args(args)
        .output()
        .unwrap();
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into(),
        String::from_utf8_lossy(&out.stderr).into(),
    )
}

#[test]
fn run_grounds_the_instruction_and_prints_each_step() {
    // The README's command: the shipped bundle acts.
    let (ok, out, err) = cliport(&["run", "pack the gray blocks in the brown box"]);
    assert!(ok, "{err}");
    assert!(
        out.contains("task: packing-boxes-pairs-seen-colors"),
        "{out}"
    );
    assert!(
        out.contains("goal: pack all the gray blocks into the brown box"),
        "{out}"
    );
    assert!(
        out.contains("agent: cliport (weights ") && out.contains("weights/tabletop-fast)"),
        "{out}"
    );
    assert!(
        out.contains("step 1: pick px (row ") && out.contains("yaw ") && out.contains("conf "),
        "{out}"
    );
    assert!(out.contains("final score: "), "{out}");
    // The expert on request: it solves the scene, and there is nothing to note.
    let (ok, out, err) = cliport(&[
        "run",
        "--agent",
        "oracle",
        "pack the gray blocks in the brown box",
    ]);
    assert!(ok && out.contains("agent: oracle"), "{err}");
    assert!(
        out.contains("conf 1.00") && out.contains("final score: 1.000"),
        "{out}"
    );
    // Each pick names what it held, judged against the goal.
    assert!(out.contains("        picked: gray block (goal)"), "{out}");
    assert!(
        out.contains("picks: ") && out.contains(" of a goal object"),
        "{out}"
    );
    assert!(
        err.is_empty(),
        "asked for the oracle: nothing to note, got {err}"
    );
}

#[test]
fn the_weights_folder_named_by_the_environment_must_hold_weights() {
    let empty = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_cliport"))
        .args(["run", "pack the gray blocks in the brown box"])
        .env("CLIPORT_WEIGHTS", empty.path())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(
        err.contains("$CLIPORT_WEIGHTS names a folder without model.safetensors"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn run_warns_but_still_runs() {
    let pics = tempfile::tempdir().unwrap();
    let (ok, out, err) = cliport(&[
        "run",
        "--seed",
        "4",
        "--save-dir",
        pics.path().to_str().unwrap(),
        "sing me a song",
    ]);
    assert!(ok, "{err}");
    assert!(err.contains("warning: no task template matches"), "{err}");
    assert!(out.contains("final score:"), "{out}");
    assert!(pics.path().join("final.png").exists() && pics.path().join("step-000.png").exists());
    let (ok, out, err) = cliport(&["run", "put the gold blocks in a red bowl"]);
    assert!(ok, "{err}");
    assert!(err.contains("`gold` is not a colour"), "{err}");
    assert!(out.contains("bowl"), "{out}");
    let (ok, _, err) = cliport(&["run", "--task", "packing-boxes", "pack it"]);
    assert!(
        !ok && err.contains("valid tasks are: ") && err.contains("packing-boxes-pairs-seen-colors"),
        "{err}"
    );
}

#[test]
fn demos_store_successful_episodes_and_refuse_bad_input() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("demos");
    let (ok, _, err) = cliport(&[
        "demos",
        "--task",
        "packing-shapes",
        "--split",
        "val",
        "--n",
        "2",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let ds = cliport::data::Dataset::open(&out).unwrap();
    assert_eq!(ds.len(), 2);
    let ep = ds.load(0).unwrap();
    assert_eq!(
        (ep.task.as_str(), ep.split.as_str(), ep.seed % 2),
        ("packing-shapes", "val", 1)
    );
    assert!(ep.total_reward > 0.99);
    assert!(std::fs::read_dir(&out).unwrap().all(|e| e
        .unwrap()
        .path()
        .extension()
        .is_some_and(|x| x == "safetensors")));

    let (ok, _, err) = cliport(&[
        "demos",
        "--task",
        "packing-shapes",
        "--split",
        "val",
        "--n",
        "0",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!ok && err.contains("0 is not in 1.."), "{err}");
    let file = dir.path().join("a-file");
    std::fs::write(&file, b"x").unwrap();
    let bad = file.join("sub");
    let (ok, _, err) = cliport(&[
        "demos",
        "--task",
        "packing-shapes",
        "--split",
        "val",
        "--n",
        "1",
        "--out",
        bad.to_str().unwrap(),
    ]);
    assert!(
        !ok && err.contains("cannot create the output folder"),
        "{err}"
    );
    let (ok, _, err) = cliport(&[
        "demos",
        "--task",
        "nope",
        "--split",
        "val",
        "--n",
        "1",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(!ok && err.contains("valid tasks are"), "{err}");
}

#[test]
fn bench_reports_every_stage_as_json() {
    let (ok, out, err) = cliport(&[
        "bench",
        "--json",
        "--episodes",
        "1",
        "--task",
        "put-block-in-bowl-seen",
    ]);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let row = &v["tabletop"]["tasks"][0];
    assert_eq!(row["task"], "put-block-in-bowl-seen-colors");
    for k in [
        "reset_ms",
        "render_ms",
        "oracle_ms",
        "pick_place_ms",
        "episode_ms",
        "mean_reward",
    ] {
        assert!(row[k].as_f64().is_some_and(|x| x >= 0.0), "{k}: {row}");
    }
    let (ok, _, err) = cliport(&["bench", "--stages", "tabletop,warp-drive"]);
    assert!(!ok && err.contains("stages are"), "{err}");
}

#[test]
fn bench_times_model_act_and_eval_throughput() {
    let (ok, out, err) = cliport(&[
        "bench",
        "--json",
        "--stages",
        "model,eval",
        "--preset",
        "tiny",
        "--episodes",
        "1",
        "--task",
        "packing-shapes",
    ]);
    assert!(ok, "{err}");
    let v: serde_json::Value = serde_json::from_str(&out).unwrap();
    let acts = v["model"]["acts"].as_array().expect("act timings");
    assert_eq!(acts.len(), 2);
    assert!(acts[1]["total_s"].as_f64().is_some_and(|s| s > 0.0));
    assert!(v["model"]["peak_rss_gib"].as_f64().is_some_and(|g| g > 0.0));
    let eval = v["eval"].as_array().expect("throughput rows");
    assert_eq!(eval[0]["task"], "packing-shapes");
    assert!(eval[0]["episodes_per_minute"]
        .as_f64()
        .is_some_and(|x| x > 0.0));
    let (ok, _, err) = cliport(&["bench", "--stages", "model", "--preset", "huge"]);
    assert!(!ok && err.contains("presets are"), "{err}");
}

#[test]
fn run_refuses_an_empty_instruction_and_cuts_an_overlong_one() {
    let (ok, _, err) = cliport(&["run", "   "]);
    assert!(!ok && err.contains("instruction is empty"), "{err}");
    let long = format!(
        "pack the gray blocks in the brown box{}",
        " and then please do it very carefully".repeat(12)
    );
    let (ok, out, err) = cliport(&["run", &long]);
    assert!(ok, "{err}");
    assert!(err.contains("more than CLIP's context of 77"), "{err}");
    assert!(out.contains("final score"), "{out}");
}

#[test]
fn demos_relabel_the_shipped_agents_rollouts_with_the_expert() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("relabelled");
    let (ok, _, err) = cliport(&[
        "demos",
        "--task",
        "put-block-in-bowl-seen-colors",
        "--split",
        "train",
        "--n",
        "2",
        "--first-seed",
        "4000",
        "--relabel",
        "weights/tabletop-fast",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(ok, "{err}");
    let ds = cliport::data::Dataset::open(&out).unwrap();
    assert_eq!(ds.len(), 2, "every rollout is kept, solved or not");
    for i in 0..2 {
        let ep = ds.load(i).unwrap();
        assert_eq!(ep.seed, 4000 + 2 * i as u64);
        assert!(ep.steps() > 0);
        // The stored actions are the expert's: certain (the agent's confidences are softmax
        // probabilities), with the pick on an object (a raised cell).
        for (obs, a) in ep.observations.iter().zip(&ep.actions) {
            assert_eq!((a.pick_confidence, a.place_confidence), (1.0, 1.0));
            let h = obs.height[a.pick_px.row * cliport::vocab::OBS_W + a.pick_px.col];
            assert!(
                h > 0.005,
                "the label's pick at {:?} is {h} m high",
                a.pick_px
            );
        }
    }
    let (ok, _, err) = cliport(&[
        "demos",
        "--task",
        "packing-shapes",
        "--split",
        "train",
        "--n",
        "1",
        "--relabel",
        dir.path().join("no-such-bundle").to_str().unwrap(),
        "--out",
        dir.path().join("x").to_str().unwrap(),
    ]);
    assert!(!ok, "a missing agent is refused");
    assert!(!dir.path().join("x").exists(), "nothing is created");
    assert!(err.contains("no-such-bundle"), "{err}");
}
