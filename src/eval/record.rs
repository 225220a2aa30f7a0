//! One finished episode of a sweep, as stored on disk and in the JSON report.

use super::sweep::Job;
use serde::{Deserialize, Serialize};

/// What running one episode gave (before it is tied to its place in a sweep).
#[derive(Debug, Clone, PartialEq)]
pub struct EpisodeOutcome {
    /// The instruction the agent received (the first one if it changed during the episode).
    pub instruction: String,
    /// Reward gained at each step.
    pub rewards: Vec<f64>,
    /// Sum of the gains (the episode score, partial credit in [0, 1]).
    pub total_reward: f64,
    pub steps: usize,
    /// Whether the task reported every goal done.
    pub success: bool,
    /// Actions whose pick held nothing ([`crate::episode::EpisodeResult::missed_picks`]).
    pub missed_picks: usize,
    /// Actions whose pick held a goal object still to be placed
    /// ([`crate::episode::EpisodeResult::picked_goal`]).
    pub picked_goal: usize,
    /// Actions whose pick held another object (a distractor, or a goal object already placed).
    pub picked_other: usize,
    /// Actions whose pick held nothing.
    pub picked_nothing: usize,
}

/// One episode record. Field names are part of the `--json` schema.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpisodeRecord {
    pub task: String,
    pub seed: u64,
    pub template: String,
    pub instruction: String,
    pub rewards: Vec<f64>,
    pub steps: usize,
    pub success: bool,
    pub total_reward: f64,
    pub template_index: usize,
    /// Position in the unsharded sweep (orders merged shards).
    pub job: usize,
    /// Actions whose pick held nothing (0 in records written before this field existed).
    #[serde(default)]
    pub missed_picks: usize,
    /// Actions whose pick held a goal object still to be placed. Absent (`None`) in records
    /// written before the pick classification existed: unknown, not 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub picked_goal: Option<usize>,
    /// Actions whose pick held another object (absent in older records).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub picked_other: Option<usize>,
    /// Actions whose pick held nothing (absent in older records; else equal to `missed_picks`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub picked_nothing: Option<usize>,
}

/// Rounds to 1e-6. Such values survive a JSON round trip bit for bit (a short decimal parses
/// exactly), so a resumed or merged sweep reproduces an uninterrupted one exactly.
pub fn quantize(x: f64) -> f64 {
    if x.is_finite() {
        (x * 1e6).round() / 1e6
    } else {
        x
    }
}

impl EpisodeRecord {
    /// Ties an outcome to its job, rounding rewards with [`quantize`].
    pub fn new(job: &Job, outcome: EpisodeOutcome) -> Self {
        Self {
            task: job.task.clone(),
            seed: job.seed,
            template: job.template.clone(),
            instruction: outcome.instruction,
            rewards: outcome.rewards.into_iter().map(quantize).collect(),
            steps: outcome.steps,
            success: outcome.success,
            total_reward: quantize(outcome.total_reward),
            template_index: job.template_index,
            job: job.index,
            missed_picks: outcome.missed_picks,
            picked_goal: Some(outcome.picked_goal),
            picked_other: Some(outcome.picked_other),
            picked_nothing: Some(outcome.picked_nothing),
        }
    }

    /// The pick counts (goal, other, nothing), if this record has all three.
    pub fn pick_counts(&self) -> Option<[usize; 3]> {
        Some([self.picked_goal?, self.picked_other?, self.picked_nothing?])
    }

    /// Whether this record is the result of `job` (same place, task, template and seed).
    pub fn is_for(&self, job: &Job) -> bool {
        self.job == job.index
            && self.task == job.task
            && self.seed == job.seed
            && self.template_index == job.template_index
            && self.template == job.template
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantized_values_round_trip_through_json() {
        let mut x = 0.0f64;
        for i in 0..2000 {
            x += 1.0 / (3.0 + i as f64);
            let q = quantize(x.fract());
            let s = serde_json::to_string(&q).unwrap();
            let back: f64 = serde_json::from_str(&s).unwrap();
            assert_eq!(back.to_bits(), q.to_bits(), "{q} via {s}");
        }
        assert_eq!(quantize(1.0 / 3.0), 0.333333);
    }

    #[test]
    fn record_matches_its_job_only() {
        let job = Job {
            index: 4,
            task: "t".into(),
            template_index: 1,
            template: "go {x}".into(),
            from_prompts: true,
            seed: 7,
        };
        let out = EpisodeOutcome {
            instruction: "go red".into(),
            rewards: vec![0.5, 0.5],
            total_reward: 1.0,
            steps: 2,
            success: true,
            missed_picks: 3,
            picked_goal: 1,
            picked_other: 0,
            picked_nothing: 3,
        };
        let rec = EpisodeRecord::new(&job, out);
        assert!(rec.is_for(&job));
        assert_eq!(rec.missed_picks, 3);
        assert_eq!(rec.pick_counts(), Some([1, 0, 3]));
        let other = Job {
            seed: 9,
            ..job.clone()
        };
        assert!(!rec.is_for(&other));
        let json = serde_json::to_string(&rec).unwrap();
        assert_eq!(serde_json::from_str::<EpisodeRecord>(&json).unwrap(), rec);
        // A record stored before the field existed still reads (resumed sweeps), as 0.
        let old = json.replace(",\"missed_picks\":3", "");
        assert_ne!(old, json);
        let read: EpisodeRecord = serde_json::from_str(&old).unwrap();
        assert_eq!(read.missed_picks, 0);
    }

    #[test]
    fn records_without_pick_counts_read_as_absent_and_stay_so() {
        // A record as `cliport eval` wrote it before picks were classified.
        let old = r#"{"task":"packing-shapes","seed":10001,"template":"pack the {shape}",
            "instruction":"pack the heart","rewards":[1.0],"steps":1,"success":true,
            "total_reward":1.0,"template_index":0,"job":0,"missed_picks":0}"#;
        let rec: EpisodeRecord = serde_json::from_str(old).unwrap();
        assert_eq!(
            (rec.picked_goal, rec.picked_other, rec.picked_nothing),
            (None, None, None)
        );
        assert_eq!(rec.pick_counts(), None);
        // Written again, the fields stay absent rather than turning into zeros.
        let json = serde_json::to_string(&rec).unwrap();
        assert!(!json.contains("picked_"), "{json}");
        assert_eq!(serde_json::from_str::<EpisodeRecord>(&json).unwrap(), rec);
        // A new record writes them.
        let new = EpisodeRecord {
            picked_goal: Some(1),
            picked_other: Some(0),
            picked_nothing: Some(0),
            ..rec
        };
        let json = serde_json::to_string(&new).unwrap();
        assert!(
            json.contains("\"picked_goal\":1,\"picked_other\":0,\"picked_nothing\":0"),
            "{json}"
        );
    }
}
