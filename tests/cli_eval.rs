//! `cliport eval` and `cliport merge` as a user runs them: outputs, and clear errors for bad input.

use std::path::Path;
use std::process::{Command, Output};

fn cliport(args: &[&str], dir: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_cliport"))
        .args(args)
        .current_dir(dir)
        .output()
        .unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn eval_writes_table_json_csv_and_chart_and_merge_joins_shards() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    std::fs::write(
        d.join("p.txt"),
        "pack the {shape} in the brown box\nplease pack the {shape}\n",
    )
    .unwrap();
    let common = [
        "eval",
        "--tasks",
        "packing-shapes",
        "--prompts",
        "p.txt",
        "--episodes",
        "2",
        "--split",
        "val",
    ];
    let mut args = common.to_vec();
    args.extend([
        "--json",
        "all/r.json",
        "--csv",
        "all/r.csv",
        "--chart",
        "all/r.svg",
    ]);
    let o = cliport(&args, d);
    assert!(o.status.success(), "{}", stderr(&o));
    let table = String::from_utf8_lossy(&o.stdout);
    assert!(table.starts_with("| task | template |"), "{table}");
    assert!(
        table.contains("| packing-shapes | `please pack the {shape}` | 2 |"),
        "{table}"
    );
    // The expert always picks the named shape.
    assert!(
        table
            .lines()
            .next()
            .unwrap()
            .ends_with("| missed picks / ep | picked goal % | picked other % | picked nothing % |"),
        "{table}"
    );
    assert!(table.contains("| 0.00 | 100.0 | 0.0 | 0.0 |"), "{table}");
    let csv = std::fs::read_to_string(d.join("all/r.csv")).unwrap();
    assert_eq!(csv.lines().count(), 3, "{csv}");
    assert!(
        csv.starts_with("task,agent,template_index,template,episodes,mean_reward,ci95,success_rate,mean_steps,mean_missed_picks,picked_goal,picked_other,picked_nothing\n"),
        "{csv}"
    );
    assert!(csv.lines().nth(1).unwrap().ends_with(",0,1,0,0"), "{csv}");
    assert!(std::fs::read_to_string(d.join("all/r.svg"))
        .unwrap()
        .contains("</svg>"));
    let whole: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d.join("all/r.json")).unwrap()).unwrap();
    assert_eq!(whole["meta"]["split"], "val");
    assert_eq!(whole["episodes"][0]["seed"], 1);

    for s in ["1/2", "2/2"] {
        let mut args = common.to_vec();
        let json = format!("s{}.json", &s[..1]);
        args.extend(["--shard", s, "--json", &json]);
        let o = cliport(&args, d);
        assert!(o.status.success(), "{}", stderr(&o));
    }
    let o = cliport(&["merge", "s2.json", "s1.json", "--json", "m.json"], d);
    assert!(o.status.success(), "{}", stderr(&o));
    let merged: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d.join("m.json")).unwrap()).unwrap();
    assert_eq!(merged["summary"], whole["summary"]);
    assert_eq!(merged["episodes"], whole["episodes"]);

    // Another sweep (different episodes) cannot be merged in.
    let o = cliport(
        &[
            "eval",
            "--task",
            "packing-shapes",
            "--episodes",
            "1",
            "--json",
            "x.json",
        ],
        d,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let o = cliport(&["merge", "s1.json", "x.json", "--json", "bad.json"], d);
    assert!(!o.status.success());
    assert!(
        stderr(&o).contains("belongs to another sweep"),
        "{}",
        stderr(&o)
    );
    assert!(!d.join("bad.json").exists(), "nothing written on failure");
}

#[test]
fn bad_input_gives_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec!["eval", "--task", "packing-boxes"],
            "packing-boxes-pairs-seen-colors, packing-boxes-pairs-unseen-colors",
        ),
        (
            vec!["eval", "--task", "packing-shapes", "--shard", "3/2"],
            "--shard 3/2: i must be between 1 and n",
        ),
        (
            vec!["eval", "--task", "packing-shapes", "--episodes", "0"],
            "--episodes",
        ),
        (
            vec!["eval", "--task", "packing-shapes", "--prompts", "empty.txt"],
            "empty.txt: no templates",
        ),
        (
            vec!["eval", "--task", "packing-shapes", "--prompts", "nope.txt"],
            "cannot read prompts from nope.txt",
        ),
        (
            vec![
                "eval",
                "--task",
                "packing-shapes",
                "--agent",
                "cliport",
                "--weights",
                "no-such-folder",
            ],
            "no such weights folder",
        ),
        (
            vec!["eval", "--task", "packing-shapes", "--weights", "w"],
            "only apply to --agent cliport",
        ),
        (
            vec![
                "eval",
                "--task",
                "packing-shapes",
                "--json",
                "file.txt/r.json",
            ],
            "--json file.txt/r.json",
        ),
        (
            vec!["merge", "notreport.json", "--json", "m.json"],
            "notreport.json is not a sweep report",
        ),
        (
            vec!["merge", "missing.json", "--json", "m.json"],
            "cannot read missing.json",
        ),
    ];
    std::fs::write(d.join("empty.txt"), "# nothing here\n").unwrap();
    std::fs::write(d.join("file.txt"), "x").unwrap();
    std::fs::write(d.join("notreport.json"), "{\"summary\": []}").unwrap();
    for (args, expected) in cases {
        let o = cliport(&args, d);
        assert!(!o.status.success(), "{args:?} should fail");
        assert!(stderr(&o).contains(expected), "{args:?}: {}", stderr(&o));
    }
}

#[test]
fn run_save_dir_writes_step_pictures_and_a_gif() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let o = cliport(
        &[
            "run",
            "--agent",
            "oracle",
            "pack the heart in the brown box",
            "--save-dir",
            "pics",
        ],
        d,
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let pics = d.join("pics");
    let step = image::open(pics.join("step-000.png")).unwrap().to_rgb8();
    assert_eq!(
        step.width(),
        320,
        "one panel for the oracle (160 cells × 2)"
    );
    assert!(pics.join("final.png").is_file());
    assert!(std::fs::read(pics.join("episode.gif"))
        .unwrap()
        .starts_with(b"GIF89a"));
}

#[test]
fn eval_with_the_learned_agent_draws_its_heatmaps() {
    use cliport::model::{keys::formula_state_dict, ModelConfig};
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    formula_state_dict(&ModelConfig::tiny())
        .unwrap()
        .save_safetensors(&d.join("tiny.safetensors"))
        .unwrap();
    let args = [
        "eval",
        "--agent",
        "cliport",
        "--checkpoint",
        "tiny.safetensors",
        "--task",
        "packing-shapes",
        "--episodes",
        "1",
        "--json",
        "r.json",
        "--save-dir",
        "pics",
    ];
    let o = cliport(&args, d);
    assert!(o.status.success(), "{}", stderr(&o));
    let r: serde_json::Value =
        serde_json::from_slice(&std::fs::read(d.join("r.json")).unwrap()).unwrap();
    assert_eq!(r["summary"][0]["agent"], "cliport");
    assert_eq!(r["meta"]["weights"], "tiny.safetensors");
    let step = image::open(d.join("pics/packing-shapes/t00-s10001/step-000.png"))
        .unwrap()
        .to_rgb8();
    assert!(
        step.width() > 3 * 320,
        "colour + pick + place panels: width {}",
        step.width()
    );
}
