//! Sweeps end to end with the real simulator and the scripted expert: prompt validation,
//! resume after an interruption, shards + merge, and the JSON schema.

use cliport::eval::{
    eval_throughput, merge_reports, plan_sweep, run_sweep, AgentSpec, EpisodeStore, EvalError,
    PromptError, RunOptions, Shard, SimEpisodes, SweepDef, SweepReport, SweepRequest,
};
use cliport::tasks::{task_names, Split};
use std::path::{Path, PathBuf};

const TASKS: [&str; 2] = ["packing-shapes", "put-block-in-bowl-seen-colors"];

fn prompts_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("prompts")
}

fn request(tasks: &[&str], prompts: Option<PathBuf>, episodes: usize) -> SweepRequest {
    SweepRequest {
        tasks: tasks.iter().map(|s| s.to_string()).collect(),
        prompts,
        episodes,
        split: Split::Test,
        first_seed: None,
        agent: AgentSpec::Oracle,
        observation: Default::default(),
    }
}

/// A small sweep: two tasks × two templates × three seeds.
fn small_def(dir: &Path) -> SweepDef {
    std::fs::write(
        dir.join("packing-shapes.txt"),
        "pack the {shape} in the brown box\n{shape} in box\n",
    )
    .unwrap();
    std::fs::write(
        dir.join("put-block-in-bowl.txt"),
        "put the {pick_color} blocks in a {bowl_color} bowl\n{pick_color} to {bowl_color}\n",
    )
    .unwrap();
    plan_sweep(&request(&TASKS, Some(dir.to_path_buf()), 3)).unwrap()
}

fn run(def: &SweepDef, opts: &RunOptions) -> SweepReport {
    let mut source = SimEpisodes::new(Split::Test, None, None);
    run_sweep(def, &mut source, opts, &cliport::eval::Silent).unwrap()
}

/// The parts of a report that must not depend on how the sweep was run.
fn results_json(r: &SweepReport) -> String {
    serde_json::to_string(&(&r.summary, &r.episodes)).unwrap()
}

#[test]
fn repository_prompt_sets_fit_every_task() {
    let names = task_names();
    let tasks: Vec<&str> = names.iter().map(String::as_str).collect();
    let def = plan_sweep(&request(&tasks, Some(prompts_dir()), 1)).unwrap();
    assert_eq!(def.tasks.len(), names.len());
    for t in &def.tasks {
        assert!(t.from_prompts);
        assert!(
            t.templates.len() >= 10,
            "{}: {} templates",
            t.task,
            t.templates.len()
        );
    }
    // The original phrasing comes first in every family.
    let first =
        |name: &str| def.tasks.iter().find(|t| t.task == name).unwrap().templates[0].clone();
    assert_eq!(first("packing-shapes"), "pack the {shape} in the brown box");
    assert_eq!(
        first("put-block-in-bowl-unseen-colors"),
        "put the {pick_color} blocks in a {bowl_color} bowl"
    );
    assert_eq!(
        first("packing-boxes-pairs-seen-colors"),
        "pack all the {colors} blocks into the brown box"
    );
    assert_eq!(
        first("stack-block-pyramid-seq-unseen-colors"),
        "put the {pick_color} block on {place}"
    );
    assert_eq!(
        first("towers-of-hanoi-seq-seen-colors"),
        "move the {pick_color} ring to the {place}"
    );
    assert_eq!(
        first("assembling-kits-seq-seen-colors"),
        "put the {pick_color} {shape} in the {hole} hole"
    );
    assert_eq!(
        first("separating-piles-unseen-colors"),
        "push the pile of {block_color} blocks into the {square_color} square"
    );
    assert_eq!(first("align-rope"), "align the rope from {direction}");
}

#[test]
fn bad_templates_are_refused_with_file_and_line() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("p.txt");
    std::fs::write(
        &file,
        "pack the {shape} in the brown box\n\npack the {shap} away\n",
    )
    .unwrap();
    let err = plan_sweep(&request(&["packing-shapes"], Some(file.clone()), 2)).unwrap_err();
    assert!(
        matches!(
            err,
            EvalError::Prompt(PromptError::UnknownPlaceholder { line: 3, .. })
        ),
        "{err}"
    );
    let msg = err.to_string();
    assert!(
        msg.starts_with(&format!(
            "{}:3: unknown placeholder {{shap}}",
            file.display()
        )),
        "{msg}"
    );
    assert!(msg.contains("{shape}"), "lists what the task fills: {msg}");

    std::fs::write(&file, "# c\nput the {pick_color} blocks in a bowl\n").unwrap();
    let err = plan_sweep(&request(
        &["put-block-in-bowl-seen-colors"],
        Some(file.clone()),
        2,
    ))
    .unwrap_err();
    assert!(
        err.to_string().starts_with(&format!(
            "{}:2: the template lacks {{bowl_color}}",
            file.display()
        )),
        "{err}"
    );

    std::fs::write(&file, "\n# nothing\n").unwrap();
    let err = plan_sweep(&request(&["packing-shapes"], Some(file.clone()), 2)).unwrap_err();
    assert!(
        matches!(err, EvalError::Prompt(PromptError::Empty { .. })),
        "{err}"
    );

    // A folder without a file for the task.
    std::fs::remove_file(&file).unwrap();
    std::fs::write(dir.path().join("packing-shapes.txt"), "pack the {shape}\n").unwrap();
    let err = plan_sweep(&request(
        &["put-block-in-bowl-seen-colors"],
        Some(dir.path().into()),
        2,
    ))
    .unwrap_err();
    assert!(
        matches!(err, EvalError::Prompt(PromptError::NoFileForTask { .. })),
        "{err}"
    );
}

#[test]
fn unknown_task_lists_valid_names_and_zero_episodes_is_refused() {
    let err = plan_sweep(&request(&["packing-boxes"], None, 2)).unwrap_err();
    let msg = err.to_string();
    assert!(matches!(err, EvalError::UnknownTask { .. }));
    for name in task_names() {
        assert!(msg.contains(&name), "{msg}");
    }
    assert!(matches!(
        plan_sweep(&request(&["packing-shapes"], None, 0)),
        Err(EvalError::NoEpisodes(0))
    ));
    assert!(matches!(
        plan_sweep(&request(&[" "], None, 1)),
        Err(EvalError::NoTasks { .. })
    ));
}

#[test]
fn without_prompts_the_task_template_is_used_and_recorded() {
    let def = plan_sweep(&request(&["packing-shapes"], None, 2)).unwrap();
    assert_eq!(def.seeds, vec![10001, 10003]);
    assert!(!def.tasks[0].from_prompts);
    let report = run(&def, &RunOptions::default());
    assert_eq!(report.summary.len(), 1);
    assert_eq!(
        report.summary[0].template,
        "pack the {shape} in the brown box"
    );
    for e in &report.episodes {
        assert!(
            e.instruction.starts_with("pack the ") && e.instruction.ends_with(" in the brown box"),
            "{}",
            e.instruction
        );
        assert!(!e.instruction.contains('{'));
    }
}

#[test]
fn templates_change_only_the_instruction() {
    let dir = tempfile::tempdir().unwrap();
    let def = small_def(dir.path());
    let report = run(&def, &RunOptions::default());
    let eps = &report.episodes;
    assert_eq!(eps.len(), 12);
    // Same task and seed under two templates: same rewards, different words.
    for (a, b) in [(0usize, 3usize), (6, 9)] {
        assert_eq!(
            (eps[a].task.as_str(), eps[a].seed),
            (eps[b].task.as_str(), eps[b].seed)
        );
        assert_eq!(eps[a].rewards, eps[b].rewards);
        assert_ne!(eps[a].instruction, eps[b].instruction);
    }
    assert!(
        eps[9].instruction.contains(" to "),
        "{}",
        eps[9].instruction
    );
}

#[test]
fn interrupted_sweep_resumes_to_the_uninterrupted_result() {
    let dir = tempfile::tempdir().unwrap();
    let def = small_def(dir.path());
    let whole = run(&def, &RunOptions::default());
    assert!(whole.meta.complete);

    let out = dir.path().join("out");
    let store = EpisodeStore::open(&out, &def).unwrap();
    let first = run(
        &def,
        &RunOptions {
            store: Some(&store),
            max_new_episodes: Some(5),
            ..Default::default()
        },
    );
    assert!(!first.meta.complete);
    assert_eq!(first.episodes.len(), 5);
    // A restart opens the folder afresh, as a new process would.
    let store = EpisodeStore::open(&out, &def).unwrap();
    let second = run(
        &def,
        &RunOptions {
            store: Some(&store),
            max_new_episodes: Some(4),
            ..Default::default()
        },
    );
    assert_eq!(second.episodes.len(), 9);
    let store = EpisodeStore::open(&out, &def).unwrap();
    let last = run(
        &def,
        &RunOptions {
            store: Some(&store),
            ..Default::default()
        },
    );
    assert!(last.meta.complete);
    assert_eq!(results_json(&last), results_json(&whole));
    assert_eq!(std::fs::read_dir(out.join("episodes")).unwrap().count(), 12);

    // The folder belongs to this sweep: another definition is refused.
    let mut other = def.clone();
    other.seeds.push(10007);
    assert!(EpisodeStore::open(&out, &other).is_err());
}

#[test]
fn merged_shards_equal_the_unsharded_run() {
    let dir = tempfile::tempdir().unwrap();
    let def = small_def(dir.path());
    let whole = run(&def, &RunOptions::default());
    let shards: Vec<(String, SweepReport)> = ["1/2", "2/2"]
        .iter()
        .map(|s| {
            let shard: Shard = s.parse().unwrap();
            let r = run(
                &def,
                &RunOptions {
                    shard: Some(shard),
                    ..Default::default()
                },
            );
            assert!(r.meta.complete && r.meta.shard == Some(shard));
            assert_eq!(r.episodes.len(), 6);
            // Round trip through the JSON files, as `cliport merge` reads them.
            let path = dir.path().join(format!("shard{}.json", shard.index));
            r.write_json(&path).unwrap();
            (
                path.display().to_string(),
                SweepReport::read_json(&path).unwrap(),
            )
        })
        .collect();
    // Shards given in any order.
    let merged = merge_reports(&[shards[1].clone(), shards[0].clone()]).unwrap();
    assert!(merged.meta.complete && merged.meta.shard.is_none());
    assert_eq!(results_json(&merged), results_json(&whole));
    let partial = merge_reports(&shards[..1]).unwrap();
    assert!(!partial.meta.complete);

    // Refused: the same shard twice, and shards of another sweep.
    assert!(merge_reports(&[shards[0].clone(), shards[0].clone()]).is_err());
    let other = plan_sweep(&request(&["packing-shapes"], None, 2)).unwrap();
    let foreign = run(
        &other,
        &RunOptions {
            shard: Some("1/2".parse().unwrap()),
            ..Default::default()
        },
    );
    let err = merge_reports(&[shards[0].clone(), ("other.json".into(), foreign)]).unwrap_err();
    assert!(
        err.to_string()
            .contains("other.json belongs to another sweep"),
        "{err}"
    );
}

#[test]
fn reports_from_before_pick_classification_merge_with_shares_absent() {
    let dir = tempfile::tempdir().unwrap();
    let def = plan_sweep(&request(&["packing-shapes"], None, 2)).unwrap();
    let shard = |s: &str| {
        run(
            &def,
            &RunOptions {
                shard: Some(s.parse().unwrap()),
                ..Default::default()
            },
        )
    };
    // Shard 1 as an older `cliport eval` wrote it: no pick counts anywhere.
    let mut old: serde_json::Value = serde_json::from_str(&shard("1/2").to_json()).unwrap();
    for part in ["episodes", "summary"] {
        for item in old[part].as_array_mut().unwrap() {
            let fields = item.as_object_mut().unwrap();
            for key in ["picked_goal", "picked_other", "picked_nothing"] {
                assert!(fields.remove(key).is_some(), "{part}.{key}");
            }
        }
    }
    let old_path = dir.path().join("old.json");
    std::fs::write(&old_path, old.to_string()).unwrap();
    let old = SweepReport::read_json(&old_path).unwrap();
    assert_eq!(old.episodes[0].picked_goal, None);
    assert_eq!(old.summary[0].picked_goal, None);
    let new = shard("2/2");
    assert_eq!(new.episodes[0].picked_goal, Some(new.episodes[0].steps));

    let merged = merge_reports(&[("old.json".into(), old), ("new.json".into(), new)]).unwrap();
    assert!(merged.meta.complete);
    assert_eq!(merged.episodes[0].picked_goal, None);
    assert!(merged.episodes[1].picked_goal.is_some());
    // The row mixes an episode of unknown picks with a known one: its shares are unknown.
    let row = &merged.summary[0];
    assert_eq!(
        (row.picked_goal, row.picked_other, row.picked_nothing),
        (None, None, None)
    );
    assert!(
        merged.to_markdown().contains("| — | — | — |"),
        "{}",
        merged.to_markdown()
    );
    let csv = merged.to_csv();
    assert!(csv.lines().nth(1).unwrap().ends_with(",,,"), "{csv}");
    let json: serde_json::Value = serde_json::from_str(&merged.to_json()).unwrap();
    assert!(json["summary"][0].get("picked_goal").is_none(), "{json}");
    assert!(json["episodes"][0].get("picked_goal").is_none(), "{json}");
    assert_eq!(json["episodes"][1]["picked_other"], 0);
}

#[test]
fn json_report_has_the_documented_schema() {
    let def = plan_sweep(&request(&["packing-shapes"], None, 2)).unwrap();
    let report = run(&def, &RunOptions::default());
    let v: serde_json::Value = serde_json::from_str(&report.to_json()).unwrap();
    let summary = v["summary"].as_array().unwrap();
    assert_eq!(summary.len(), 1);
    for (key, kind) in [
        ("task", "string"),
        ("agent", "string"),
        ("template", "string"),
        ("episodes", "number"),
        ("mean_reward", "number"),
        ("success_rate", "number"),
        ("mean_steps", "number"),
        ("mean_missed_picks", "number"),
        ("ci95", "number"),
        ("picked_goal", "number"),
        ("picked_other", "number"),
        ("picked_nothing", "number"),
    ] {
        assert_eq!(json_kind(&summary[0][key]), kind, "summary.{key}");
    }
    assert_eq!(summary[0]["agent"], "oracle");
    assert_eq!(summary[0]["episodes"], 2);
    let episodes = v["episodes"].as_array().unwrap();
    assert_eq!(episodes.len(), 2);
    for (key, kind) in [
        ("task", "string"),
        ("seed", "number"),
        ("template", "string"),
        ("instruction", "string"),
        ("rewards", "array"),
        ("steps", "number"),
        ("success", "bool"),
        ("missed_picks", "number"),
        ("picked_goal", "number"),
        ("picked_other", "number"),
        ("picked_nothing", "number"),
    ] {
        assert_eq!(json_kind(&episodes[0][key]), kind, "episodes.{key}");
    }
    // The expert's picks always hold a piece, and it is the named shape.
    assert_eq!(summary[0]["mean_missed_picks"], 0.0);
    assert_eq!(summary[0]["picked_goal"], 1.0);
    assert_eq!(summary[0]["picked_other"], 0.0);
    assert_eq!(summary[0]["picked_nothing"], 0.0);
    for e in episodes {
        assert_eq!(e["picked_goal"], e["steps"], "{e}");
    }
    let meta = &v["meta"];
    for (key, kind) in [
        ("weights", "null"),
        ("version", "string"),
        ("git_revision", "string"),
        ("machine", "string"),
        ("wall_time_s", "number"),
    ] {
        assert_eq!(json_kind(&meta[key]), kind, "meta.{key}");
    }
    // The summary agrees with the episodes it summarises.
    let mean: f64 = episodes
        .iter()
        .map(|e| {
            e["rewards"]
                .as_array()
                .unwrap()
                .iter()
                .map(|r| r.as_f64().unwrap())
                .sum::<f64>()
        })
        .sum::<f64>()
        / 2.0;
    assert!((summary[0]["mean_reward"].as_f64().unwrap() - mean).abs() < 1e-5);
}

#[test]
fn throughput_counts_whole_episodes() {
    let rows = eval_throughput(&["packing-shapes".to_string()], 2, &AgentSpec::Oracle).unwrap();
    assert_eq!(rows.len(), 1);
    let r = &rows[0];
    assert_eq!(
        (r.task.as_str(), r.agent.as_str(), r.episodes),
        ("packing-shapes", "oracle", 2)
    );
    assert!(
        r.wall_s > 0.0
            && (r.episodes_per_minute - 120.0 / r.wall_s).abs() < 1e-6 * r.episodes_per_minute
    );
    assert!((0.0..=1.0).contains(&r.mean_reward));
    assert!(eval_throughput(&["packing-shapes".to_string()], 0, &AgentSpec::Oracle).is_err());
    let model = AgentSpec::Cliport {
        weights: None,
        checkpoint: None,
    };
    // No weights named: the shipped bundle acts.
    let rows = eval_throughput(&["packing-shapes".to_string()], 1, &model).unwrap();
    assert_eq!((rows[0].agent.as_str(), rows[0].episodes), ("cliport", 1));
}

fn json_kind(v: &serde_json::Value) -> &'static str {
    match v {
        serde_json::Value::Null => "null",
        serde_json::Value::Bool(_) => "bool",
        serde_json::Value::Number(_) => "number",
        serde_json::Value::String(_) => "string",
        serde_json::Value::Array(_) => "array",
        serde_json::Value::Object(_) => "object",
    }
}

/// A stand-in learned agent: always the same action, a peaked pick map, and it remembers
/// every instruction it was given.
struct Listener {
    heard: std::sync::Arc<std::sync::Mutex<Vec<String>>>,
    maps: cliport::agent::Affordances,
}

impl cliport::agent::Agent for Listener {
    fn name(&self) -> &str {
        "listener"
    }
    fn act(
        &mut self,
        _obs: &cliport::vocab::Observation,
        instruction: &str,
    ) -> Result<cliport::vocab::Action, cliport::agent::AgentError> {
        self.heard.lock().unwrap().push(instruction.to_string());
        let px = cliport::vocab::Pixel::new(160, 80);
        let (x, y) = cliport::vocab::pixel_to_world(px);
        let pose = cliport::vocab::Pose::from_yaw([x, y, 0.0], 0.0);
        Ok(cliport::vocab::Action {
            pick: pose,
            place: pose,
            pick_px: px,
            place_px: px,
            rot: cliport::Rotations::EXPERT.index(0),
            pick_confidence: 1.0,
            place_confidence: 1.0,
        })
    }
    fn affordances(&self) -> Option<&cliport::agent::Affordances> {
        Some(&self.maps)
    }
}

#[test]
fn agent_hears_only_the_filled_template_and_pictures_show_its_maps() {
    use cliport::eval::{EpisodeSource, Job};
    use cliport::vocab::{OBS_H, OBS_W};
    let heard = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let cells = OBS_H * OBS_W;
    let mut pick = vec![0.0f32; cells];
    pick[160 * OBS_W + 80] = 1.0;
    let maps = cliport::agent::Affordances {
        pick,
        place: vec![1.0 / cells as f32; cells],
        place_rot: 0,
    };
    let agent = Listener {
        heard: heard.clone(),
        maps,
    };
    let dir = tempfile::tempdir().unwrap();
    let mut source = SimEpisodes::new(Split::Test, Some(Box::new(agent)), Some(dir.path()));
    let job = Job {
        index: 0,
        task: "put-block-in-bowl-seen-colors".into(),
        template_index: 1,
        template: "{pick_color} to {bowl_color}".into(),
        from_prompts: true,
        seed: 10001,
    };
    let out = source.run(&job).unwrap();
    let heard = heard.lock().unwrap().clone();
    assert_eq!(heard.len(), out.steps);
    assert!(!heard.is_empty());
    for h in &heard {
        let words: Vec<&str> = h.split(' ').collect();
        assert_eq!((words.len(), words[1]), (3, "to"), "{h}");
    }
    assert_eq!(out.instruction, heard[0]);
    let pics = SimEpisodes::picture_dir(dir.path(), &job);
    let step = image::open(pics.join("step-000.png")).unwrap().to_rgb8();
    let fin = image::open(pics.join("final.png")).unwrap().to_rgb8();
    assert!(
        step.width() > 2 * fin.width(),
        "three panels with the agent's maps: {} vs {}",
        step.width(),
        fin.width()
    );
    assert!(pics.join("episode.gif").is_file());
}

/// The learned agent through the whole sweep path, on the tiny preset's formula weights saved
/// as a bundle folder (the full preset is too slow for tests).
#[test]
fn cliport_agent_from_a_weights_folder_runs_a_sweep() {
    use cliport::model::{keys::formula_state_dict, ModelConfig};
    let dir = tempfile::tempdir().unwrap();
    let bundle = dir.path().join("bundle");
    std::fs::create_dir_all(&bundle).unwrap();
    formula_state_dict(&ModelConfig::tiny())
        .unwrap()
        .save_safetensors(&bundle.join(cliport::eval::BUNDLE_WEIGHTS))
        .unwrap();
    let agent = AgentSpec::Cliport {
        weights: Some(bundle.clone()),
        checkpoint: None,
    };
    let req = SweepRequest {
        agent: agent.clone(),
        ..request(&["packing-shapes"], None, 1)
    };
    let def = plan_sweep(&req).unwrap();
    assert_eq!(def.weights.as_deref(), Some(bundle.to_str().unwrap()));
    let built = cliport::eval::build_agent(&agent).unwrap().unwrap();
    assert_eq!(built.name(), "cliport");
    let mut source = SimEpisodes::new(Split::Test, Some(built), None);
    let report = run_sweep(
        &def,
        &mut source,
        &RunOptions::default(),
        &cliport::eval::Silent,
    )
    .unwrap();
    assert_eq!(report.summary[0].agent, "cliport");
    assert_eq!(report.episodes.len(), 1);
    assert_eq!(
        report.episodes[0].steps, 1,
        "packing-shapes allows one attempt"
    );
    assert!((0.0..=1.0).contains(&report.episodes[0].total_reward));
}
