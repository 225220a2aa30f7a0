//! Per (task, template) statistics of a sweep.

use super::record::{quantize, EpisodeRecord};
use serde::{Deserialize, Serialize};

/// One row of the summary. Field names are part of the `--json` schema.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SummaryRow {
    pub task: String,
    pub agent: String,
    pub template: String,
    pub episodes: usize,
    /// Mean episode score (the paper's "success" number, partial credit).
    pub mean_reward: f64,
    /// Fraction of episodes the task reported fully solved.
    pub success_rate: f64,
    pub mean_steps: f64,
    /// Mean count of actions per episode whose pick held nothing (a stuck agent repeats them).
    #[serde(default)]
    pub mean_missed_picks: f64,
    /// Half-width of the normal-approximation 95 % interval of `mean_reward`:
    /// 1.96 · s / √n with the sample standard deviation s (0 for one episode).
    pub ci95: f64,
    pub template_index: usize,
    /// Share of the row's picks that held a goal object still to be placed (count / all
    /// picks). Absent when a record of the row predates the pick classification, or when the
    /// row has no picks.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub picked_goal: Option<f64>,
    /// Share of picks that held another object (a distractor, or a goal object already placed).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub picked_other: Option<f64>,
    /// Share of picks that held nothing.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub picked_nothing: Option<f64>,
}

/// Shares (goal, other, nothing) of all picks of `rs`; `None` unless every record has its
/// counts and there is at least one pick.
fn pick_shares(rs: &[&EpisodeRecord]) -> Option<[f64; 3]> {
    let mut sums = [0usize; 3];
    for r in rs {
        let c = r.pick_counts()?;
        for (s, c) in sums.iter_mut().zip(c) {
            *s += c;
        }
    }
    let total: usize = sums.iter().sum();
    (total > 0).then(|| sums.map(|c| quantize(c as f64 / total as f64)))
}

/// Groups records by (task, template) in the order they first appear (the sweep's order when
/// records are sorted by job) and computes each group's row. Values are rounded to 1e-6.
pub fn summarize(records: &[EpisodeRecord], agent: &str) -> Vec<SummaryRow> {
    let mut groups: Vec<((String, usize), Vec<&EpisodeRecord>)> = Vec::new();
    for r in records {
        let key = (r.task.clone(), r.template_index);
        match groups.iter_mut().find(|(k, _)| *k == key) {
            Some((_, v)) => v.push(r),
            None => groups.push((key, vec![r])),
        }
    }
    groups
        .into_iter()
        .map(|((task, template_index), rs)| {
            let n = rs.len() as f64;
            let shares = pick_shares(&rs);
            let mean = rs.iter().map(|r| r.total_reward).sum::<f64>() / n;
            let var = if rs.len() > 1 {
                rs.iter()
                    .map(|r| (r.total_reward - mean).powi(2))
                    .sum::<f64>()
                    / (n - 1.0)
            } else {
                0.0
            };
            SummaryRow {
                task,
                agent: agent.to_string(),
                template: rs[0].template.clone(),
                episodes: rs.len(),
                mean_reward: quantize(mean),
                success_rate: quantize(rs.iter().filter(|r| r.success).count() as f64 / n),
                mean_steps: quantize(rs.iter().map(|r| r.steps as f64).sum::<f64>() / n),
                mean_missed_picks: quantize(
                    rs.iter().map(|r| r.missed_picks as f64).sum::<f64>() / n,
                ),
                ci95: quantize(1.96 * var.sqrt() / n.sqrt()),
                template_index,
                picked_goal: shares.map(|s| s[0]),
                picked_other: shares.map(|s| s[1]),
                picked_nothing: shares.map(|s| s[2]),
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rec(task: &str, ti: usize, total: f64, steps: usize, success: bool) -> EpisodeRecord {
        EpisodeRecord {
            task: task.into(),
            seed: 0,
            template: format!("t{ti}"),
            instruction: String::new(),
            rewards: vec![total],
            steps,
            success,
            total_reward: total,
            template_index: ti,
            job: 0,
            missed_picks: 0,
            picked_goal: Some(steps),
            picked_other: Some(0),
            picked_nothing: Some(0),
        }
    }

    #[test]
    fn groups_in_order_and_computes_statistics() {
        let mut rs = vec![
            rec("b", 0, 1.0, 2, true),
            rec("b", 0, 0.5, 4, false),
            rec("a", 1, 1.0, 1, true),
            rec("b", 0, 0.0, 6, false),
        ];
        rs[3].missed_picks = 5;
        (rs[3].picked_goal, rs[3].picked_other, rs[3].picked_nothing) = (Some(0), Some(1), Some(5));
        let rows = summarize(&rs, "oracle");
        assert_eq!(rows.len(), 2);
        assert_eq!(
            (
                rows[0].task.as_str(),
                rows[0].template_index,
                rows[0].episodes
            ),
            ("b", 0, 3)
        );
        assert_eq!(rows[0].mean_reward, 0.5);
        assert_eq!(rows[0].success_rate, quantize(1.0 / 3.0));
        assert_eq!(rows[0].mean_steps, 4.0);
        assert_eq!(rows[0].mean_missed_picks, quantize(5.0 / 3.0));
        assert_eq!(rows[1].mean_missed_picks, 0.0);
        // s = 0.5, n = 3 → 1.96 · 0.5 / √3
        assert_eq!(rows[0].ci95, quantize(1.96 * 0.5 / 3f64.sqrt()));
        assert_eq!(rows[1].ci95, 0.0);
        assert_eq!(rows[1].agent, "oracle");
        // Picks of row 0: 2 + 4 + 0 goal, 1 other, 5 nothing out of 12.
        assert_eq!(rows[0].picked_goal, Some(0.5));
        assert_eq!(rows[0].picked_other, Some(quantize(1.0 / 12.0)));
        assert_eq!(rows[0].picked_nothing, Some(quantize(5.0 / 12.0)));
        assert_eq!(
            (
                rows[1].picked_goal,
                rows[1].picked_other,
                rows[1].picked_nothing
            ),
            (Some(1.0), Some(0.0), Some(0.0))
        );
    }

    #[test]
    fn pick_shares_are_absent_over_old_records_or_no_picks() {
        let mut old = rec("a", 0, 1.0, 2, true);
        (old.picked_goal, old.picked_other, old.picked_nothing) = (None, None, None);
        let rows = summarize(
            &[rec("a", 0, 1.0, 2, true), old, rec("b", 0, 0.0, 0, false)],
            "oracle",
        );
        // One record of row `a` does not know its picks: the row's shares are unknown, not 0.
        assert_eq!(
            (
                rows[0].picked_goal,
                rows[0].picked_other,
                rows[0].picked_nothing
            ),
            (None, None, None)
        );
        // Row `b` took no action: there is no share to give.
        assert_eq!(rows[1].picked_goal, None);
        let json = serde_json::to_string(&rows[0]).unwrap();
        assert!(!json.contains("picked_"), "{json}");
        assert_eq!(serde_json::from_str::<SummaryRow>(&json).unwrap(), rows[0]);
    }
}
