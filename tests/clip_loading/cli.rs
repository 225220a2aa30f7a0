//! The `tokenize` and `tokenizer` subcommands of the binary.

use std::process::Command;

fn cliport() -> Command {
    Command::new(env!("CARGO_BIN_EXE_cliport"))
}

#[test]
fn tokenize_prints_ids_and_warns_when_cut() {
    let out = cliport()
        .args(["tokenize", "a photo of a cat"])
        .output()
        .expect("run cliport");
    assert!(out.status.success());
    assert_eq!(
        String::from_utf8_lossy(&out.stdout).trim(),
        "49406 320 1125 539 320 2368 49407"
    );
    assert!(out.stderr.is_empty());

    let long = "block ".repeat(100);
    let out = cliport()
        .args(["tokenize", &long])
        .output()
        .expect("run cliport");
    assert!(out.status.success());
    let ids: Vec<&str> = std::str::from_utf8(&out.stdout)
        .expect("utf8")
        .split_whitespace()
        .collect();
    assert_eq!(ids.len(), 77);
    assert_eq!(ids[76], "49407");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("warning") && err.contains("102 tokens"),
        "{err}"
    );
}

#[test]
fn tokenizer_build_command() {
    let dir = tempfile::tempdir().expect("tempdir");
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("weights/clip-tokenizer");
    let out = cliport()
        .args(["tokenizer", "--merges"])
        .arg(root.join("bpe_simple_vocab_16e6.txt.gz"))
        .arg("--out")
        .arg(dir.path())
        .output()
        .expect("run cliport");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let built = std::fs::read(dir.path().join("tokenizer.json")).expect("built");
    let shipped = std::fs::read(root.join("tokenizer.json")).expect("shipped");
    assert!(built == shipped);
    // A wrong merges file is an error, and nothing is left behind.
    let bad = dir.path().join("bad.txt");
    std::fs::write(&bad, "#version\nnot merges\n").expect("write");
    let out2 = dir.path().join("out2");
    let out = cliport()
        .args(["tokenizer", "--merges"])
        .arg(&bad)
        .arg("--out")
        .arg(&out2)
        .output()
        .expect("run cliport");
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("merges"));
    assert!(!out2.join("tokenizer.json").exists());
}

#[test]
fn clip_timings_for_cliport_bench() {
    let t = cliport::diagnostics::clip_bench::clip_timings(1).expect("timings");
    assert_eq!(t.runs, 1);
    for (name, d) in [
        ("encode_text", t.encode_text),
        ("encode_text_feature", t.encode_text_feature),
        ("prepool_320", t.prepool_320),
    ] {
        assert!(d.as_nanos() > 0, "{name} took no time");
    }
}
