//! Shared by the crash tests (kill, disk full): running the built `cliport` as a child process,
//! killing it at seeded moments, and checking what it left on disk.

#![allow(dead_code)]

pub mod fidelity;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// A `cliport` command with its output discarded (a killed child's output is of no use).
pub fn cliport(args: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_cliport"));
    c.args(["--threads", "1"]).args(args);
    c
}

/// One solved oracle episode for training, written by `demos` into `dir`.
pub fn demos_for_training(dir: &Path) {
    run_ok(
        cliport(&[
            "demos",
            "--task",
            "put-block-in-bowl-seen-colors",
            "--split",
            "train",
        ])
        .args(["--n", "1", "--out", dir.to_str().unwrap()]),
    );
}

/// `train` of the tiny preset (2 rotations, no validation, a checkpoint every step) on
/// `demos` into `out`, up to `steps`.
pub fn tiny_train(demos: &Path, out: &Path, steps: u32) -> Command {
    let mut c = cliport(&[
        "train",
        "--preset",
        "tiny",
        "--rotations",
        "2",
        "--val-episodes",
        "0",
        "--save-every",
        "1",
    ]);
    c.args(["--steps", &steps.to_string()]);
    c.args([
        "--data",
        demos.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    c
}

/// Runs `cmd` to its end; panics with its stderr when it fails. Returns how long it took.
pub fn run_ok(cmd: &mut Command) -> Duration {
    let t = Instant::now();
    let o = cmd.stdin(Stdio::null()).output().expect("spawn cliport");
    assert!(
        o.status.success(),
        "{:?} failed: {}",
        cmd,
        String::from_utf8_lossy(&o.stderr)
    );
    t.elapsed()
}

/// Starts `cmd` and sends it SIGKILL after `after`, unless it ends first. `None` if killed,
/// else how long it ran.
pub fn kill_after(cmd: &mut Command, after: Duration) -> Option<Duration> {
    let mut child = cmd
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("spawn cliport");
    let t = Instant::now();
    loop {
        if child.try_wait().expect("wait").is_some() {
            return Some(t.elapsed());
        }
        if t.elapsed() >= after {
            // std's kill is SIGKILL on Unix: no handler, no clean-up, as a scheduler's kill -9.
            child.kill().expect("kill");
            child.wait().expect("reap");
            return None;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// Kills runs of `command` at seeded moments until `kills` runs were killed, calling `check`
/// after each kill with its moment. A run that ends before its moment (the machine was faster
/// than when `span` was measured) makes its own time the new span, and `reset` starts the
/// work over, so that the kills land inside runs. Returns the kills (at most 4 × `kills` tries).
pub fn kill_repeatedly(
    seed: u64,
    kills: usize,
    mut span: Duration,
    (lo, hi): (f64, f64),
    mut command: impl FnMut() -> Command,
    mut reset: impl FnMut(),
    mut check: impl FnMut(Duration),
) -> usize {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut killed = 0;
    for _ in 0..4 * kills {
        if killed == kills {
            break;
        }
        let at = span.mul_f64(rng.random_range(lo..hi));
        match kill_after(&mut command(), at) {
            None => {
                killed += 1;
                check(at);
            }
            Some(ran) => {
                span = ran;
                reset();
            }
        }
    }
    killed
}

/// Every file under `dir` (relative paths, sorted), folders recursed.
pub fn files_under(dir: &Path) -> Vec<PathBuf> {
    fn walk(root: &Path, d: &Path, out: &mut Vec<PathBuf>) {
        let Ok(entries) = std::fs::read_dir(d) else {
            return;
        };
        for e in entries.flatten() {
            let p = e.path();
            if p.is_dir() {
                walk(root, &p, out);
            } else if let Ok(rel) = p.strip_prefix(root) {
                out.push(rel.to_path_buf());
            }
        }
    }
    let mut out = Vec::new();
    walk(dir, dir, &mut out);
    out.sort();
    out
}

/// The temporary files of the atomic writer (`.tmp-…`), which no reader looks at.
pub fn is_writer_temp(p: &Path) -> bool {
    p.file_name()
        .and_then(|n| n.to_str())
        .is_some_and(|n| n.starts_with(".tmp-") || n.starts_with(".cliport-write-test-"))
}
