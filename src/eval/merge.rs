//! `cliport merge`: joins shard reports of one sweep into one report with the same schema.

use super::meta::Meta;
use super::report::SweepReport;
use std::collections::BTreeMap;

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum MergeError {
    #[error("nothing to merge: give at least one report")]
    NoInputs,
    #[error("{other} belongs to another sweep than {first} (sweep ids {other_id} and {first_id}): only shards of one `cliport eval` (same tasks, prompts, episodes, split, seeds and agent) can be merged")]
    DifferentSweeps {
        first: String,
        first_id: String,
        other: String,
        other_id: String,
    },
    #[error(
        "episode {job} ({task} seed {seed}) is in both {a} and {b}: was one shard given twice?"
    )]
    Duplicate {
        job: usize,
        task: String,
        seed: u64,
        a: String,
        b: String,
    },
    #[error("{file}: episode {job} does not match its sweep's definition (the file was edited or damaged)")]
    Foreign { file: String, job: usize },
}

fn distinct(values: impl Iterator<Item = String>) -> String {
    let mut out: Vec<String> = Vec::new();
    for v in values {
        if !out.contains(&v) {
            out.push(v);
        }
    }
    out.join("; ")
}

/// Merges `(name, report)` pairs (names are used in errors). The result has every episode of
/// the inputs in sweep order, summaries recomputed, `shard: null`, wall times summed, and
/// `complete` telling whether the whole sweep is covered.
pub fn merge_reports(inputs: &[(String, SweepReport)]) -> Result<SweepReport, MergeError> {
    let Some((first_name, first)) = inputs.first() else {
        return Err(MergeError::NoInputs);
    };
    let def = &first.meta.sweep;
    let jobs = def.jobs();
    let mut owner: BTreeMap<usize, &str> = BTreeMap::new();
    let mut episodes = Vec::new();
    for (name, r) in inputs {
        if r.meta.sweep_id != first.meta.sweep_id || r.meta.sweep != *def {
            return Err(MergeError::DifferentSweeps {
                first: first_name.clone(),
                first_id: first.meta.sweep_id.clone(),
                other: name.clone(),
                other_id: r.meta.sweep_id.clone(),
            });
        }
        for e in &r.episodes {
            if !jobs.get(e.job).is_some_and(|j| e.is_for(j)) {
                return Err(MergeError::Foreign {
                    file: name.clone(),
                    job: e.job,
                });
            }
            if let Some(a) = owner.insert(e.job, name) {
                return Err(MergeError::Duplicate {
                    job: e.job,
                    task: e.task.clone(),
                    seed: e.seed,
                    a: a.to_string(),
                    b: name.clone(),
                });
            }
            episodes.push(e.clone());
        }
    }
    let metas: Vec<&Meta> = inputs.iter().map(|(_, r)| &r.meta).collect();
    let meta = Meta {
        weights: first.meta.weights.clone(),
        version: distinct(metas.iter().map(|m| m.version.clone())),
        git_revision: distinct(metas.iter().map(|m| m.git_revision.clone())),
        machine: distinct(metas.iter().map(|m| m.machine.clone())),
        wall_time_s: metas.iter().map(|m| m.wall_time_s).sum(),
        agent: first.meta.agent.clone(),
        split: first.meta.split.clone(),
        sweep_id: first.meta.sweep_id.clone(),
        shard: None,
        planned_episodes: def.len(),
        finished_episodes: episodes.len(),
        complete: episodes.len() == def.len(),
        sweep: def.clone(),
    };
    Ok(SweepReport::new(episodes, meta))
}
