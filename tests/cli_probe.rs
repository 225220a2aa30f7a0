//! `cliport probe` as a user runs it: the table, the JSON rows, and clear errors.

use std::path::Path;
use std::process::{Command, Output};

fn cliport(args: &[&str], dir: &Path) -> Output {
    Command::new(env!("CARGO_BIN_EXE_cliport"))
        .args(args)
        .current_dir(dir)
        .output()
        .unwrap()
}

#[test]
fn probe_prints_a_table_and_writes_a_row_per_task() {
    let dir = tempfile::tempdir().unwrap();
    let o = cliport(
        &[
            "probe",
            "--task",
            "packing-boxes-pairs-seen-colors,put-block-in-bowl-seen-colors",
            "--episodes",
            "2",
            "--split",
            "val",
            "--json",
            "out/probe.json",
        ],
        dir.path(),
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    let table = String::from_utf8_lossy(&o.stdout);
    assert!(
        table.contains("| task | states | picked named | exchanged: new |"),
        "{table}"
    );
    let v: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("out/probe.json")).unwrap()).unwrap();
    let rows = v["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2);
    for r in rows {
        for k in ["named_share", "exchanged_share", "exchanged_old_share"] {
            let x = r[k].as_f64().unwrap();
            assert!((0.0..=1.0).contains(&x), "{k} = {x}");
        }
        assert!(r["states"].as_u64().unwrap() >= 2, "{r}");
        assert!(r["sensitivity"]["up3"].as_f64().is_some(), "{r}");
    }
    assert_eq!(rows[0]["task"], "packing-boxes-pairs-seen-colors");
}

#[test]
fn probe_refuses_an_unknown_task_and_missing_weights_writing_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let o = cliport(
        &[
            "probe",
            "--task",
            "no-such-task",
            "--episodes",
            "1",
            "--json",
            "p.json",
        ],
        dir.path(),
    );
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("no-such-task") && err.contains("packing-shapes"),
        "{err}"
    );
    assert!(!dir.path().join("p.json").exists());
    let o = cliport(
        &[
            "probe",
            "--task",
            "packing-shapes",
            "--weights",
            "nowhere",
            "--json",
            "p.json",
        ],
        dir.path(),
    );
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("nowhere"), "{err}");
    assert!(!dir.path().join("p.json").exists());
}
