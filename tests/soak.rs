//! Soak: 2000 oracle episodes and 200 agent episodes (the shipped bundle) in one process, over
//! every task, with the resident memory measured after a warm-up and at the end. Run on demand:
//! `cargo test --release --test soak -- --ignored --nocapture` (about 10 minutes on 2 cores).
//! `SOAK_ORACLE=N` / `SOAK_AGENT=N` run fewer episodes.

use cliport::episode::{run_episode, EpisodeOptions, Policy};
use cliport::tasks::{make_task_in, task_names, Split};
use cliport::CliportAgent;
use std::time::Instant;

const MAX_GROWTH_MB: f64 = 50.0;

/// Resident set size of this process, in MB (`VmRSS` of /proc/self/status).
fn rss_mb() -> f64 {
    let status = std::fs::read_to_string("/proc/self/status").expect("/proc/self/status");
    let kb: f64 = status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .expect("VmRSS");
    kb / 1024.0
}

fn env_count(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

#[test]
#[ignore = "soak: minutes long; run with --ignored"]
fn thousands_of_episodes_keep_memory_flat() {
    cliport::threads::fix_op_threads(Some(1));
    let (n_oracle, n_agent) = (env_count("SOAK_ORACLE", 2000), env_count("SOAK_AGENT", 200));
    let (warm_oracle, warm_agent) = ((n_oracle / 20).max(1), (n_agent / 10).max(1));
    let names = task_names();
    let mut tasks: Vec<_> = names
        .iter()
        .map(|n| make_task_in(n, Split::Test).expect("task"))
        .collect();
    let mut agent = CliportAgent::load("weights/tabletop-fast/model.safetensors".as_ref(), None)
        .expect("the shipped bundle");
    let opts = EpisodeOptions::default();
    let t = Instant::now();
    let mut samples = Vec::new();
    let mut baseline = None;
    let (mut oracle_reward, mut agent_reward) = (0.0, 0.0);
    // Warm-up first (some of each kind), then the rest; the baseline is taken in between.
    let plan: Vec<(bool, usize)> = (0..warm_oracle)
        .map(|i| (false, i))
        .chain((0..warm_agent).map(|i| (true, i)))
        .chain((warm_oracle..n_oracle).map(|i| (false, i)))
        .chain((warm_agent..n_agent).map(|i| (true, i)))
        .collect();
    for (k, &(is_agent, i)) in plan.iter().enumerate() {
        if k == warm_oracle + warm_agent {
            baseline = Some(rss_mb());
            eprintln!(
                "after warm-up ({warm_oracle} oracle + {warm_agent} agent episodes, {:.0} s): RSS {:.1} MB",
                t.elapsed().as_secs_f64(),
                baseline.unwrap_or(0.0)
            );
        }
        let task = tasks[i % names.len()].as_mut();
        let seed = 10001 + 2 * (i / names.len()) as u64;
        let policy = if is_agent {
            Policy::Agent(&mut agent)
        } else {
            Policy::Oracle
        };
        let r = run_episode(task, seed, policy, &opts).expect("episode");
        if is_agent {
            agent_reward += r.total_reward;
        } else {
            oracle_reward += r.total_reward;
        }
        if k % 100 == 99 {
            samples.push((k + 1, rss_mb()));
            eprintln!(
                "{} episodes, {:.0} s: RSS {:.1} MB",
                k + 1,
                t.elapsed().as_secs_f64(),
                rss_mb()
            );
        }
    }
    let end = rss_mb();
    let base = baseline.unwrap_or(end);
    let peak = samples.iter().map(|s| s.1).fold(end, f64::max);
    eprintln!(
        "soak: {n_oracle} oracle episodes (mean reward {:.3}) + {n_agent} agent episodes (mean reward {:.3}) in {:.0} s; RSS after warm-up {base:.1} MB, at the end {end:.1} MB (growth {:+.1} MB), peak sampled {peak:.1} MB",
        oracle_reward / n_oracle.max(1) as f64,
        agent_reward / n_agent.max(1) as f64,
        t.elapsed().as_secs_f64(),
        end - base
    );
    assert!(
        end - base <= MAX_GROWTH_MB,
        "RSS grew by {:.1} MB after the warm-up (allowed {MAX_GROWTH_MB})",
        end - base
    );
}
