//! The spatula push primitive (spec `tasks.md` §5.5) on a kinematic blade.
//!
//! The blade (0.05 m wide across the push, 0.005 m thick, 0.11 m tall) comes down behind the
//! start point, sweeps in a straight line at [`PUSH_SPEED`] and lifts away; the objects it meets
//! are pushed by contact. As in the original, the start moves 2 cm back along the push direction
//! and the sweep stops 5 cm short of the commanded end. Every motion is a fixed number of physics
//! steps (no wall clock), so a push is deterministic.

use super::suction::{PrimitiveOutcome, Touch};
use super::world::{World, RELEASE_MIN_STEPS, SETTLE_BUDGET, TIME_STEP};
use crate::vocab::Pose;
use rapier3d::math::{Pose as RPose, Rotation, Vector};
use rapier3d::prelude::{ColliderBuilder, RigidBodyBuilder};

/// Blade extents: thickness along the push, width across it, height.
pub const BLADE_SIZE: [f32; 3] = [0.005, 0.05, 0.11];
/// Height of the blade's lower edge above the table during the sweep (pile blocks are 1 cm).
pub const BLADE_BOTTOM: f32 = 0.002;
/// The start is moved back this far along the push direction.
pub const PUSH_START_BACK: f64 = 0.02;
/// The sweep ends this far short of the commanded end.
pub const PUSH_END_SHORT: f64 = 0.05;
/// Sweep speed (m/s).
pub const PUSH_SPEED: f32 = 0.25;
/// The blade comes down from this height above its sweep height…
const DESCENT: f32 = 0.03;
/// …in this many steps.
const DESCENT_STEPS: usize = 12;

impl World {
    /// One spatula push from `start` to `end` (only their x, y are used). The outcome's `picked`
    /// is the rigid object under the start point (what the push was aimed at), if any;
    /// `released_at` is `None`.
    pub fn push(&mut self, start: &Pose, end: &Pose) -> PrimitiveOutcome {
        self.refresh();
        let (touched, _) = self.tip_contact(start);
        let picked = match touched {
            Touch::Object(id) if !self.is_fixed(id) => Some(id),
            _ => None,
        };
        let (dx, dy) = (
            end.position[0] - start.position[0],
            end.position[1] - start.position[1],
        );
        let len = dx.hypot(dy);
        if len > 1e-6 {
            let (ux, uy) = (dx / len, dy / len);
            let p0 = [
                start.position[0] - ux * PUSH_START_BACK,
                start.position[1] - uy * PUSH_START_BACK,
            ];
            let sweep = (len + PUSH_START_BACK - PUSH_END_SHORT).max(0.0);
            self.sweep_blade(p0, [ux, uy], sweep as f32);
        }
        let settle = self.settle_between(RELEASE_MIN_STEPS, SETTLE_BUDGET);
        self.tool = RPose::translation(end.position[0] as f32, end.position[1] as f32, 0.31);
        PrimitiveOutcome {
            touched,
            picked,
            released_at: None,
            settle,
        }
    }

    /// Lowers the blade at `p0`, sweeps it `distance` along the unit direction `dir`, removes it.
    fn sweep_blade(&mut self, p0: [f64; 2], dir: [f64; 2], distance: f32) {
        let yaw = dir[1].atan2(dir[0]) as f32;
        let rot = Rotation::from_rotation_z(yaw);
        let centre_z = BLADE_BOTTOM + BLADE_SIZE[2] / 2.0;
        let at = |s: f32, dz: f32| {
            RPose::from_parts(
                Vector::new(
                    p0[0] as f32 + dir[0] as f32 * s,
                    p0[1] as f32 + dir[1] as f32 * s,
                    centre_z + dz,
                ),
                rot,
            )
        };
        let (body, _) = self.physics.insert(
            RigidBodyBuilder::kinematic_position_based().pose(at(0.0, DESCENT)),
            ColliderBuilder::cuboid(
                BLADE_SIZE[0] / 2.0,
                BLADE_SIZE[1] / 2.0,
                BLADE_SIZE[2] / 2.0,
            )
            .friction(0.5),
        );
        // Everything may be in the way: wake every rigid object.
        let bodies: Vec<_> = self
            .objects
            .iter()
            .flatten()
            .filter(|o| !o.fixed)
            .map(|o| o.body)
            .collect();
        for b in bodies {
            self.physics.wake_up(b, true);
        }
        for k in 1..=DESCENT_STEPS {
            let dz = DESCENT * (1.0 - k as f32 / DESCENT_STEPS as f32);
            self.move_blade(body, at(0.0, dz));
        }
        let per_step = PUSH_SPEED * TIME_STEP;
        let n = (distance / per_step).ceil() as usize;
        for k in 1..=n {
            let s = (k as f32 * per_step).min(distance);
            self.move_blade(body, at(s, 0.0));
        }
        // Lift away: a few steps up, then the blade is gone.
        for k in 1..=DESCENT_STEPS {
            let dz = DESCENT * k as f32 / DESCENT_STEPS as f32;
            self.move_blade(body, at(distance, dz));
        }
        self.physics.remove_body_with_colliders(body, true);
        self.dirty = true;
    }

    fn move_blade(&mut self, body: rapier3d::prelude::RigidBodyHandle, to: RPose) {
        if let Some(b) = self.physics.bodies.get_mut(body) {
            b.set_next_kinematic_position(to);
        }
        self.step();
    }
}
