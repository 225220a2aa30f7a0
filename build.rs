//! Stamps the source revision into the library at build time (`CLIPORT_GIT_REVISION`, with
//! `-dirty` when the checkout had changes), so reports name it without running git later.
//! "unknown" when the source is not a git checkout (a crates.io download, a tarball).

use std::process::Command;

fn git(args: &[&str]) -> Option<std::process::Output> {
    Command::new("git")
        .args(args)
        .output()
        .ok()
        .filter(|o| o.status.success())
}

fn main() {
    let rev = git(&["rev-parse", "HEAD"])
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .filter(|r| !r.is_empty());
    let stamp = match rev {
        Some(rev) => {
            let dirty = Command::new("git")
                .args(["diff", "--quiet", "HEAD", "--"])
                .status()
                .map(|s| !s.success())
                .unwrap_or(false);
            if dirty {
                format!("{rev}-dirty")
            } else {
                rev
            }
        }
        None => "unknown".to_string(),
    };
    println!("cargo:rustc-env=CLIPORT_GIT_REVISION={stamp}");
    // A new commit, a checkout or staged changes, and any edit of the sources. Only paths that
    // exist are named: cargo reruns a build script on every build for a missing one (a source
    // tarball has no .git; in a worktree .git is a file).
    let mut watch: Vec<std::path::PathBuf> = vec!["src".into(), "Cargo.toml".into()];
    let text =
        |args: &[&str]| git(args).map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string());
    if let Some(dir) = text(&["rev-parse", "--git-dir"]) {
        let dir = std::path::PathBuf::from(dir);
        watch.push(dir.join("HEAD"));
        watch.push(dir.join("index"));
    }
    if let (Some(common), Some(head_ref)) = (
        text(&["rev-parse", "--git-common-dir"]),
        text(&["rev-parse", "--symbolic-full-name", "HEAD"]),
    ) {
        let common = std::path::PathBuf::from(common);
        watch.push(common.join(&head_ref));
        watch.push(common.join("packed-refs"));
    }
    for path in watch.iter().filter(|p| p.exists()) {
        println!("cargo:rerun-if-changed={}", path.display());
    }
}
