//! The crate as a library: the embedding example builds and runs (cargo builds examples
//! before it runs the tests), and the lean library (`--no-default-features`) pulls in none of
//! the command line's dependencies.

use std::path::PathBuf;
use std::process::Command;

/// `target/<profile>/examples/<name>`, beside this test's `deps/` folder.
fn example(name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test binary path");
    let profile_dir = exe
        .parent()
        .and_then(|deps| deps.parent())
        .expect("target/<profile>");
    profile_dir
        .join("examples")
        .join(format!("{name}{}", std::env::consts::EXE_SUFFIX))
}

#[test]
fn the_embedding_example_runs_an_episode_and_prints_a_score() {
    let bin = example("embed");
    assert!(bin.is_file(), "{} was not built", bin.display());
    let out = Command::new(&bin)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("run the example");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let score = stdout
        .lines()
        .find_map(|l| l.strip_prefix("score "))
        .and_then(|rest| rest.split_whitespace().next())
        .and_then(|s| s.parse::<f64>().ok())
        .unwrap_or_else(|| panic!("no score in:\n{stdout}"));
    assert!((0.0..=1.0).contains(&score), "{score}");
    assert!(stdout.contains("step 1: pick ("), "{stdout}");
}

/// The crates (names) of `cargo tree -e normal` with these extra arguments.
fn tree_crates(extra: &[&str]) -> Vec<String> {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = Command::new(cargo)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(["tree", "--offline", "-e", "normal", "--prefix", "none"])
        .args(["--format", "{p}"])
        .args(extra)
        .output()
        .expect("cargo tree");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| l.split_whitespace().next().map(str::to_string))
        .collect()
}

#[test]
fn the_lean_library_has_none_of_the_command_lines_dependencies() {
    let lean = tree_crates(&["--no-default-features"]);
    assert!(lean.iter().any(|c| c == "candle-core"), "{lean:?}");
    let full = tree_crates(&[]);
    for heavy in ["clap", "indicatif", "plotters", "anyhow"] {
        assert!(
            !lean.iter().any(|c| c == heavy),
            "{heavy} in the lean tree: {lean:?}"
        );
        // With the defaults (the command line) it is there, so the check above can fail.
        assert!(full.iter().any(|c| c == heavy), "{heavy} not in {full:?}");
    }
}
