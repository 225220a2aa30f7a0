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

#[cfg(test)]
mod tests {
    use super::super::meta::Meta;
    use super::super::record::{EpisodeOutcome, EpisodeRecord};
    use super::super::shard::Shard;
    use super::super::sweep::tests::def;
    use super::*;

    fn shard_report(index: usize, count: usize) -> SweepReport {
        let d = def();
        let shard = Shard { index, count };
        let eps: Vec<EpisodeRecord> = d
            .jobs()
            .iter()
            .filter(|j| shard.owns(j.index))
            .map(|j| {
                let out = EpisodeOutcome {
                    instruction: String::new(),
                    rewards: vec![0.5],
                    total_reward: 0.5,
                    steps: 1,
                    success: false,
                    missed_picks: 0,
                    picked_goal: 1,
                    picked_other: 0,
                    picked_nothing: 0,
                };
                EpisodeRecord::new(j, out)
            })
            .collect();
        let meta = Meta {
            weights: None,
            version: "v".into(),
            git_revision: "r".into(),
            machine: format!("m{index}"),
            wall_time_s: 1.5,
            agent: d.agent.clone(),
            split: d.split.clone(),
            sweep_id: d.id(),
            shard: Some(shard),
            planned_episodes: d.len(),
            finished_episodes: eps.len(),
            complete: true,
            sweep: d,
        };
        SweepReport::new(eps, meta)
    }

    #[test]
    fn merges_in_sweep_order_and_sums_provenance() {
        let m = merge_reports(&[
            ("b".into(), shard_report(2, 2)),
            ("a".into(), shard_report(1, 2)),
        ])
        .unwrap();
        assert!(m.meta.complete);
        assert_eq!(
            m.episodes.iter().map(|e| e.job).collect::<Vec<_>>(),
            (0..9).collect::<Vec<_>>()
        );
        assert_eq!(m.meta.wall_time_s, 3.0);
        assert_eq!(m.meta.machine, "m2; m1");
        assert_eq!(m.meta.version, "v");
        assert_eq!(m.summary.len(), 3);
    }

    #[test]
    fn refuses_duplicates_foreign_and_empty() {
        assert_eq!(merge_reports(&[]).unwrap_err(), MergeError::NoInputs);
        let a = shard_report(1, 2);
        assert!(matches!(
            merge_reports(&[("x".into(), a.clone()), ("y".into(), a.clone())]),
            Err(MergeError::Duplicate { .. })
        ));
        let mut edited = a.clone();
        edited.episodes[0].seed = 1;
        assert!(matches!(
            merge_reports(&[("e".into(), edited)]),
            Err(MergeError::Foreign { .. })
        ));
        let mut other = shard_report(2, 2);
        other.meta.sweep.seeds.push(5);
        other.meta.sweep_id = other.meta.sweep.id();
        assert!(matches!(
            merge_reports(&[("a".into(), a), ("o".into(), other)]),
            Err(MergeError::DifferentSweeps { .. })
        ));
    }
}
