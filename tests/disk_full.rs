//! Disk full: `demos`, `export`, `eval --out` and a training checkpoint run under a small
//! file-size limit (RLIMIT_FSIZE, set in the child before exec, with SIGXFSZ ignored so that a
//! write past the limit fails with EFBIG as on a full disk). Each must end with a clear error
//! and leave nothing half-written.

mod support;

use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Command, Stdio};
use support::{cliport, demos_for_training, files_under, run_ok, tiny_train};

/// Runs `cmd` with files limited to `bytes`; returns (success, stderr).
fn run_limited(cmd: &mut Command, bytes: u64) -> (bool, String) {
    unsafe {
        cmd.pre_exec(move || {
            let lim = libc::rlimit {
                rlim_cur: bytes as libc::rlim_t,
                rlim_max: bytes as libc::rlim_t,
            };
            if libc::setrlimit(libc::RLIMIT_FSIZE, &lim) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            libc::signal(libc::SIGXFSZ, libc::SIG_IGN);
            Ok(())
        });
    }
    let o = cmd.stdin(Stdio::null()).output().expect("spawn cliport");
    (
        o.status.success(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// Nothing but whole files of the uninterrupted run... here: no file at all may be left in
/// `dir` except `allowed` ones (which must be whole, checked by the caller).
fn assert_nothing_half_written(dir: &Path, err: &str) {
    let left = files_under(dir);
    assert!(left.is_empty(), "left behind after `{err}`: {left:?}");
}

#[test]
fn demos_on_a_full_disk_fail_clearly_and_write_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("demos");
    // One packing episode file is several MB: the first write already fails.
    let (ok, err) = run_limited(
        cliport(&[
            "demos",
            "--task",
            "packing-shapes",
            "--split",
            "train",
            "--n",
            "2",
        ])
        .args(["--out", out.to_str().unwrap()]),
        64 * 1024,
    );
    assert!(!ok, "demos succeeded under a 64 KiB file limit");
    assert!(
        err.contains("cannot write") && err.contains("File too large") && err.contains("disk"),
        "not a clear error: {err}"
    );
    assert_nothing_half_written(&out, &err);
}

#[test]
fn export_on_a_full_disk_fails_clearly_and_writes_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let demos = tmp.path().join("demos");
    demos_for_training(&demos);
    let run = tmp.path().join("run");
    run_ok(&mut tiny_train(&demos, &run, 1));
    let out = tmp.path().join("weights");
    let (ok, err) = run_limited(
        cliport(&[
            "export",
            "--checkpoint",
            run.join("ckpt-0000001").to_str().unwrap(),
        ])
        .args(["--out", out.to_str().unwrap()]),
        256 * 1024,
    );
    assert!(!ok, "export succeeded under a 256 KiB file limit");
    assert!(
        err.contains("cannot") && err.contains("File too large"),
        "not a clear error: {err}"
    );
    assert_nothing_half_written(&out, &err);
}

/// `eval --out` keeps one small record per episode: under a limit smaller than one record the
/// first record cannot be written, and the run must say so and leave no partial record (a
/// reader would take one for a finished episode).
#[test]
fn eval_records_on_a_full_disk_fail_clearly_and_write_nothing() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("records");
    let (ok, err) = run_limited(
        cliport(&[
            "eval",
            "--agent",
            "oracle",
            "--task",
            "put-block-in-bowl-seen-colors",
            "--episodes",
            "2",
        ])
        .args(["--out", out.to_str().unwrap()]),
        64,
    );
    assert!(!ok, "eval succeeded under a 64-byte file limit");
    assert!(err.contains("File too large"), "not a clear error: {err}");
    assert_nothing_half_written(&out, &err);
}

/// A training checkpoint that cannot be written fails the run clearly and leaves no
/// checkpoint folder, whole or partial, where `--resume` or `export` would look.
#[test]
fn a_training_checkpoint_on_a_full_disk_fails_clearly_and_leaves_none() {
    let tmp = tempfile::tempdir().unwrap();
    let demos = tmp.path().join("demos");
    demos_for_training(&demos);
    let run = tmp.path().join("run");
    let (ok, err) = run_limited(&mut tiny_train(&demos, &run, 1), 256 * 1024);
    assert!(!ok, "train succeeded under a 256 KiB file limit");
    assert!(
        err.contains("cannot write") && err.contains("File too large"),
        "not a clear error: {err}"
    );
    let ckpts: Vec<_> = std::fs::read_dir(&run)
        .map(|d| {
            d.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.starts_with("ckpt-") || n == "latest" || n == "best")
                .collect()
        })
        .unwrap_or_default();
    assert!(ckpts.is_empty(), "left behind after `{err}`: {ckpts:?}");
}
