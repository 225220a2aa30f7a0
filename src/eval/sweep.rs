//! What a sweep is: tasks × templates × seeds, in a fixed order, with a stable identity.

use serde::{Deserialize, Serialize};

/// The templates one task is swept over.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct TaskTemplates {
    pub task: String,
    /// Template texts in prompt-file order (the task's own template when no prompt set is given).
    pub templates: Vec<String>,
    /// `false` when `templates` is just the task's own template: the episode then uses the
    /// task's instruction unchanged.
    pub from_prompts: bool,
}

/// Everything that defines a sweep's results (and nothing about how it is run: no shard, no
/// output paths). Two runs with equal definitions produce equal episodes.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SweepDef {
    pub tasks: Vec<TaskTemplates>,
    /// `"val"` or `"test"`.
    pub split: String,
    /// The episode seeds, the same for every task and template.
    pub seeds: Vec<u64>,
    /// `"oracle"` or `"cliport"`.
    pub agent: String,
    /// Where the agent's weights came from (`None` for the oracle).
    pub weights: Option<String>,
    /// What the agent saw: `None` = the top-down maps (and the definition, and so the sweep's
    /// identity, is what it was before there was a choice), `Some("cameras")` = the fused D415
    /// camera renders.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub observation: Option<String>,
}

/// One episode of a sweep.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Job {
    /// Position in the unsharded sweep's order (task, then template, then seed).
    pub index: usize,
    pub task: String,
    pub template_index: usize,
    pub template: String,
    pub from_prompts: bool,
    pub seed: u64,
}

/// 64-bit FNV-1a: a hash that stays the same across Rust versions and machines.
fn fnv1a64(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

impl SweepDef {
    /// All episodes in order: task, then template, then seed.
    pub fn jobs(&self) -> Vec<Job> {
        let mut jobs = Vec::with_capacity(self.len());
        for t in &self.tasks {
            for (ti, template) in t.templates.iter().enumerate() {
                for &seed in &self.seeds {
                    jobs.push(Job {
                        index: jobs.len(),
                        task: t.task.clone(),
                        template_index: ti,
                        template: template.clone(),
                        from_prompts: t.from_prompts,
                        seed,
                    });
                }
            }
        }
        jobs
    }

    /// Number of episodes of the whole (unsharded) sweep.
    pub fn len(&self) -> usize {
        self.tasks.iter().map(|t| t.templates.len()).sum::<usize>() * self.seeds.len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// A short stable identity of this definition (hex), shared by all its shards.
    pub fn id(&self) -> String {
        // serde_json writes struct fields in declaration order: the bytes are canonical.
        let bytes = serde_json::to_vec(self).unwrap_or_default();
        format!("{:016x}", fnv1a64(&bytes))
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    pub(crate) fn def() -> SweepDef {
        SweepDef {
            tasks: vec![
                TaskTemplates {
                    task: "a".into(),
                    templates: vec!["x {c}".into(), "y {c}".into()],
                    from_prompts: true,
                },
                TaskTemplates {
                    task: "b".into(),
                    templates: vec!["z".into()],
                    from_prompts: false,
                },
            ],
            split: "test".into(),
            seeds: vec![10001, 10003, 10005],
            agent: "oracle".into(),
            weights: None,
            observation: None,
        }
    }

    #[test]
    fn jobs_are_task_template_seed_ordered() {
        let jobs = def().jobs();
        assert_eq!(jobs.len(), 9);
        assert_eq!(def().len(), 9);
        assert!(jobs.iter().enumerate().all(|(i, j)| j.index == i));
        assert_eq!(
            (jobs[0].task.as_str(), jobs[0].template_index, jobs[0].seed),
            ("a", 0, 10001)
        );
        assert_eq!(
            (jobs[3].task.as_str(), jobs[3].template_index, jobs[3].seed),
            ("a", 1, 10001)
        );
        assert_eq!(
            (
                jobs[8].task.as_str(),
                jobs[8].template.as_str(),
                jobs[8].from_prompts
            ),
            ("b", "z", false)
        );
    }

    #[test]
    fn id_is_stable_and_sensitive() {
        let a = def();
        assert_eq!(a.id(), def().id());
        assert_eq!(a.id().len(), 16);
        let mut b = def();
        b.seeds[2] = 10007;
        assert_ne!(a.id(), b.id());
        let mut c = def();
        c.agent = "cliport".into();
        assert_ne!(a.id(), c.id());
        // The observation is part of the identity only when it is the cameras: a top-down
        // definition serializes (and hashes) as it did before there was a choice.
        let json = serde_json::to_string(&a).unwrap();
        assert!(!json.contains("observation"), "{json}");
        let mut d = def();
        d.observation = Some("cameras".into());
        assert_ne!(a.id(), d.id());
        let back: SweepDef = serde_json::from_str(&json).unwrap();
        assert_eq!(back, a);
    }

    #[test]
    fn fnv_matches_reference_values() {
        assert_eq!(fnv1a64(b""), 0xcbf29ce484222325);
        assert_eq!(fnv1a64(b"a"), 0xaf63dc4c8601ec8c);
    }
}
