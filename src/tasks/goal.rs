//! Goal records and the reward bookkeeping shared by all tasks (spec `tasks.md` §7.1, §7.4).

use super::metric::{points_in_zone, pose_matches};
use crate::sim::{ObjectId, World};
use crate::vocab::Pose;
use std::collections::VecDeque;

/// An object a goal is about.
#[derive(Debug, Clone)]
pub struct GoalObject {
    pub id: ObjectId,
    /// Yaw symmetry in radians for the pose metric (0 = yaw ignored).
    pub symmetry: f64,
    /// Object-frame sample points for the zone metric.
    pub points: Vec<[f64; 3]>,
}

/// How a goal is scored.
#[derive(Debug, Clone)]
pub enum Metric {
    /// Fraction of objects matching an allowed target (planar `pos_eps`, yaw `rot_eps`).
    Pose { pos_eps: f64, rot_eps: f64 },
    /// Fraction of sample points inside the zone footprint and below `zmax` (zone frame).
    Zone {
        zone: Pose,
        size: [f64; 3],
        zmax: f64,
    },
}

/// One goal (§7.1).
#[derive(Debug, Clone)]
pub struct Goal {
    pub objects: Vec<GoalObject>,
    /// `matches[i][j]`: object i may go to target j.
    pub matches: Vec<Vec<bool>>,
    pub targets: Vec<Pose>,
    /// Targets reusable (only affects the expert).
    pub replace: bool,
    /// The expert turns the object to the target yaw.
    pub rotations: bool,
    pub metric: Metric,
    /// The reward this goal is worth.
    pub weight: f64,
    pub instruction: String,
    /// Slot values of this goal's instruction, for step-by-step tasks whose goals name
    /// different things (empty: the scene's slots serve every goal).
    pub slots: super::Slots,
}

impl Goal {
    /// Does object `i` (at `pose`) match target `j`? For zone goals this is the pose test with
    /// the engine defaults (1 cm, 15°), as the expert uses it.
    pub fn object_matches(&self, i: usize, pose: &Pose, j: usize) -> bool {
        let (pos_eps, rot_eps) = match self.metric {
            Metric::Pose { pos_eps, rot_eps } => (pos_eps, rot_eps),
            Metric::Zone { .. } => (DEFAULT_POS_EPS, DEFAULT_ROT_EPS),
        };
        pose_matches(
            pose,
            &self.targets[j],
            self.objects[i].symmetry,
            pos_eps,
            rot_eps,
        )
    }

    /// Whether object `i` is in its goal place now. A pose goal asks the reward's test (on an
    /// allowed target within the metric's tolerances); a zone goal asks for every sample point
    /// inside the zone (an object without sample points: the pose test against the targets).
    pub fn object_placed(&self, i: usize, world: &World) -> bool {
        let pose = world.pose(self.objects[i].id);
        let on_target = || {
            (0..self.targets.len()).any(|j| self.matches[i][j] && self.object_matches(i, &pose, j))
        };
        match &self.metric {
            Metric::Pose { .. } => on_target(),
            Metric::Zone { zone, size, zmax } => {
                let points = &self.objects[i].points;
                if points.is_empty() {
                    on_target()
                } else {
                    points_in_zone(points, &pose, zone, *size, *zmax) == points.len()
                }
            }
        }
    }

    /// The objects of this goal not yet in their goal place ([`Goal::object_placed`]).
    pub fn pending_objects(&self, world: &World) -> Vec<ObjectId> {
        (0..self.objects.len())
            .filter(|&i| !self.object_placed(i, world))
            .map(|i| self.objects[i].id)
            .collect()
    }

    /// Score of this goal in the current world, in [0, weight].
    pub fn score(&self, world: &World) -> f64 {
        if self.objects.is_empty() {
            return 0.0;
        }
        match &self.metric {
            Metric::Pose { .. } => {
                let n = (0..self.objects.len())
                    .filter(|&i| {
                        let pose = world.pose(self.objects[i].id);
                        (0..self.targets.len())
                            .any(|j| self.matches[i][j] && self.object_matches(i, &pose, j))
                    })
                    .count();
                self.weight * n as f64 / self.objects.len() as f64
            }
            Metric::Zone { zone, size, zmax } => {
                let (mut inside, mut total) = (0usize, 0usize);
                for o in &self.objects {
                    inside += points_in_zone(&o.points, &world.pose(o.id), zone, *size, *zmax);
                    total += o.points.len();
                }
                if total == 0 {
                    0.0
                } else {
                    self.weight * inside as f64 / total as f64
                }
            }
        }
    }
}

/// Default pose tolerance of the engine.
pub const DEFAULT_POS_EPS: f64 = 0.01;
/// Default yaw tolerance of the engine (15°).
pub const DEFAULT_ROT_EPS: f64 = 15.0 * std::f64::consts::PI / 180.0;

/// The goal list of an episode with the reward accumulator (§7.4).
#[derive(Debug, Clone, Default)]
pub struct Progress {
    goals: VecDeque<Goal>,
    completed_text: String,
    /// Sum of weights of completed goals (P).
    completed: f64,
    /// Total reward handed out so far (C).
    handed_out: f64,
}

impl Progress {
    pub fn new(goals: Vec<Goal>, completed_text: &str) -> Self {
        Self {
            goals: goals.into(),
            completed_text: completed_text.to_string(),
            completed: 0.0,
            handed_out: 0.0,
        }
    }

    /// The current goal.
    pub fn current(&self) -> Option<&Goal> {
        self.goals.front()
    }

    /// Scores the current goal after an action and advances the bookkeeping; returns the
    /// cumulative reward C.
    pub fn update(&mut self, world: &World) -> f64 {
        if let Some(goal) = self.goals.front() {
            let s = goal.score(world);
            self.handed_out = self.completed + s;
            if (goal.weight - s).abs() < 0.01 {
                self.completed += goal.weight;
                self.goals.pop_front();
            }
        }
        self.handed_out
    }

    /// What [`Self::update`] would hand out for `world`, without advancing.
    pub fn score(&self, world: &World) -> f64 {
        match self.goals.front() {
            Some(goal) => self.completed + goal.score(world),
            None => self.handed_out,
        }
    }

    /// Cumulative reward so far.
    pub fn total(&self) -> f64 {
        self.handed_out
    }

    pub fn done(&self) -> bool {
        self.goals.is_empty() || self.handed_out > 0.99
    }

    /// The instruction of the current goal, or the completed string.
    pub fn instruction(&self) -> String {
        self.goals
            .front()
            .map(|g| g.instruction.clone())
            .unwrap_or_else(|| self.completed_text.clone())
    }

    /// Drops all goals (the expert gave up).
    pub fn clear(&mut self) {
        self.goals.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tasks::metric::zone_points;

    fn block_goal(world: &mut World, at: [[f64; 2]; 2], target: [f64; 2], weight: f64) -> Goal {
        let objects = at
            .iter()
            .map(|p| GoalObject {
                id: world.add_block(
                    [0.04; 3],
                    Pose::from_yaw([p[0], p[1], 0.02], 0.0),
                    [255, 0, 0],
                    0.01,
                ),
                symmetry: 0.0,
                points: zone_points([0.04; 3]),
            })
            .collect();
        Goal {
            objects,
            matches: vec![vec![true]; 2],
            targets: vec![Pose::from_yaw([target[0], target[1], 0.0], 0.0)],
            replace: false,
            rotations: false,
            metric: Metric::Pose {
                pos_eps: 0.05,
                rot_eps: DEFAULT_ROT_EPS,
            },
            weight,
            instruction: "goal".into(),
            slots: Default::default(),
        }
    }

    #[test]
    fn pose_goal_gives_partial_credit_and_completes() {
        let mut w = World::new();
        // One of two blocks within 5 cm of the target.
        let g = block_goal(&mut w, [[0.5, 0.0], [0.3, 0.3]], [0.52, 0.01], 1.0);
        let b = g.objects[1].id;
        let mut p = Progress::new(vec![g], "done.");
        assert_eq!(p.update(&w), 0.5);
        assert!(!p.done());
        assert_eq!(p.instruction(), "goal");
        // Both blocks may count against the same target (no exclusivity in the reward).
        w.set_pose(b, Pose::from_yaw([0.51, 0.02, 0.02], 1.0));
        assert_eq!(p.update(&w), 1.0);
        assert!(p.done());
        assert_eq!(p.instruction(), "done.");
    }

    #[test]
    fn placed_objects_are_no_longer_pending() {
        let mut w = World::new();
        let g = block_goal(&mut w, [[0.5, 0.0], [0.3, 0.3]], [0.52, 0.01], 1.0);
        let (near, far) = (g.objects[0].id, g.objects[1].id);
        assert_eq!(g.pending_objects(&w), [far]);
        w.set_pose(far, Pose::from_yaw([0.51, 0.02, 0.02], 0.0));
        assert!(g.pending_objects(&w).is_empty());
        w.set_pose(near, Pose::from_yaw([0.7, 0.3, 0.02], 0.0));
        assert_eq!(g.pending_objects(&w), [near]);
    }

    #[test]
    fn completed_goals_stay_paid_and_rewards_can_shrink() {
        let mut w = World::new();
        let g1 = block_goal(&mut w, [[0.5, 0.0], [0.5, 0.0]], [0.5, 0.0], 0.5);
        let g2 = block_goal(&mut w, [[0.3, 0.3], [0.7, -0.3]], [0.3, 0.3], 0.5);
        let moved = g2.objects[0].id;
        let first = g1.objects[0].id;
        let mut p = Progress::new(vec![g1, g2], "done.");
        assert_eq!(p.update(&w), 0.5, "first goal complete");
        // Spoiling the first goal is not penalised; the second one scores half.
        w.set_pose(first, Pose::from_yaw([0.7, 0.4, 0.02], 0.0));
        assert_eq!(p.update(&w), 0.75);
        w.set_pose(moved, Pose::from_yaw([0.6, 0.3, 0.02], 0.0));
        assert_eq!(p.update(&w), 0.5, "partial credit can be lost");
        assert!(!p.done());
    }

    #[test]
    fn zone_goal_counts_points_in_the_container() {
        let mut w = World::new();
        let zone = Pose::from_yaw([0.5, 0.0, 0.025], 0.3);
        w.add_container([0.2, 0.2, 0.05], zone, [156, 117, 95]);
        let size = [0.05, 0.05, 0.05];
        let id = w.add_block(
            size,
            Pose::from_yaw([0.3, 0.3, 0.025], 0.0),
            [0, 0, 255],
            0.1,
        );
        let goal = Goal {
            objects: vec![GoalObject {
                id,
                symmetry: 0.0,
                points: zone_points(size),
            }],
            matches: vec![vec![true]],
            targets: vec![zone],
            replace: false,
            rotations: true,
            metric: Metric::Zone {
                zone,
                size: [0.2, 0.2, 0.05],
                zmax: 0.0525,
            },
            weight: 1.0,
            instruction: "pack".into(),
            slots: Default::default(),
        };
        assert_eq!(goal.score(&w), 0.0);
        assert_eq!(goal.pending_objects(&w), [id]);
        w.set_pose(id, Pose::from_yaw([0.52, 0.01, 0.027], 0.7));
        w.settle();
        assert_eq!(goal.score(&w), 1.0);
        assert!(
            goal.pending_objects(&w).is_empty(),
            "packed, though off its slot"
        );
        // Centred on the +x wall: one of the three x layers of sample points lies outside.
        let edge = crate::tasks::frames::apply(&zone, [0.1, 0.0, 0.0]);
        w.set_pose(id, Pose::from_yaw([edge[0], edge[1], 0.027], 0.3));
        let s = goal.score(&w);
        assert!((s - 2.0 / 3.0).abs() < 1e-9, "{s}");
        assert_eq!(
            goal.pending_objects(&w),
            [id],
            "partly outside: still to be packed"
        );
    }
}
