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
    // A new commit, a checkout or staged changes, and any edit of the sources.
    for path in [".git/HEAD", ".git/index", "src", "Cargo.toml"] {
        println!("cargo:rerun-if-changed={path}");
    }
}
