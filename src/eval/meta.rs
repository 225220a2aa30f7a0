//! Provenance of a report: program version, source revision, machine, timing.

use super::shard::Shard;
use super::sweep::SweepDef;
use serde::{Deserialize, Serialize};

/// The `meta` object of a report. Field names are part of the `--json` schema.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Meta {
    /// Where the agent's weights came from; `null` for the oracle.
    pub weights: Option<String>,
    /// Version of the `cliport` program.
    pub version: String,
    /// Git revision the program was built from (`-dirty` with uncommitted changes), or `unknown`.
    pub git_revision: String,
    /// Host name, OS, architecture and CPU count of the machine(s) that ran the episodes.
    pub machine: String,
    /// Seconds of wall time spent running episodes (summed over shards and resumed runs).
    pub wall_time_s: f64,
    pub agent: String,
    pub split: String,
    /// Identity of the sweep definition, shared by all its shards.
    pub sweep_id: String,
    /// The shard these episodes are, `null` for a whole or merged sweep.
    pub shard: Option<Shard>,
    /// Episodes of the whole sweep, and how many this report holds.
    pub planned_episodes: usize,
    pub finished_episodes: usize,
    /// Whether every episode this report is meant to hold (its shard, or all) is present.
    pub complete: bool,
    /// The full definition (tasks, templates, seeds), so shards can be merged and checked.
    pub sweep: SweepDef,
}

/// `cliport x.y.z`.
pub fn version() -> String {
    env!("CARGO_PKG_VERSION").to_string()
}

/// The source revision this program was built from (stamped in by `build.rs`; `-dirty` when
/// the checkout had changes, "unknown" outside a git checkout).
pub fn git_revision() -> String {
    env!("CLIPORT_GIT_REVISION").to_string()
}

/// `host (os arch, N CPUs)`.
pub fn machine() -> String {
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .map(|s| s.trim().to_string())
        .or_else(|| std::env::var("HOSTNAME").ok())
        .or_else(|| std::env::var("COMPUTERNAME").ok())
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| "unknown-host".to_string());
    let cpus = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1);
    format!(
        "{host} ({} {}, {cpus} CPUs)",
        std::env::consts::OS,
        std::env::consts::ARCH
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn provenance_strings_are_filled() {
        assert_eq!(version(), env!("CARGO_PKG_VERSION"));
        let m = machine();
        assert!(
            m.contains(std::env::consts::ARCH) && m.contains("CPUs"),
            "{m}"
        );
        let rev = git_revision();
        assert!(rev == "unknown" || rev.len() >= 40, "{rev}");
    }
}
