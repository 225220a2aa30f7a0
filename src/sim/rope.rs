//! The rope (spec `tasks.md` §10, align-rope): beads joined by ball joints, and how suction
//! carries a bead that is linked to others.
//!
//! A free object is moved exactly by [`World::pick_place`]; a bead cannot be, because its
//! neighbours must follow it. So a linked object is carried physically: it becomes kinematic,
//! rises [`ROPE_LIFT`] above where it was grasped, travels to the place point at [`CARRY_SPEED`]
//! dragging the rope by its joints, comes down until it touches something, and is released.
//! Every motion is a fixed number of physics steps (no wall clock).

use super::world::{ObjectId, World, TIME_STEP};
use crate::vocab::Pose;
use rapier3d::math::{Pose as RPose, Vector};
use rapier3d::prelude::{RigidBodyHandle, RigidBodyType, SphericalJointBuilder};

/// Lift height of a carried linked object (the original's rope primitive: 0.02 m).
pub const ROPE_LIFT: f32 = 0.02;
/// Horizontal speed of a carried linked object (m/s).
pub const CARRY_SPEED: f32 = 0.25;
/// Vertical speed of its lift and descent (m/s).
const VERTICAL_SPEED: f32 = 0.1;

impl World {
    /// A rope of `n` beads (mass `mass` each) hanging straight up from `base`: bead i at
    /// `base + (i + 1)·spacing` in z, each joined to the one below by a ball joint at the child's
    /// centre (`spacing` above the parent's). The two end beads take `end_color`.
    pub fn add_rope(
        &mut self,
        base: [f64; 3],
        n: usize,
        spacing: f64,
        color: [u8; 3],
        end_color: [u8; 3],
        mass: f64,
    ) -> Vec<ObjectId> {
        let mut ids: Vec<ObjectId> = Vec::with_capacity(n);
        for i in 0..n {
            let z = base[2] + spacing * (i + 1) as f64;
            let c = if i == 0 || i + 1 == n {
                end_color
            } else {
                color
            };
            let id = self.add_bead(Pose::from_yaw([base[0], base[1], z], 0.0), c, mass);
            if let (Some(&parent), Some(child)) = (ids.last(), self.body_of(id)) {
                if let Some(parent) = self.body_of(parent) {
                    let joint = SphericalJointBuilder::new()
                        .local_anchor1(Vector::new(0.0, 0.0, spacing as f32))
                        .local_anchor2(Vector::ZERO)
                        .contacts_enabled(false);
                    self.physics.insert_impulse_joint(parent, child, joint);
                }
            }
            ids.push(id);
        }
        self.dirty = true;
        ids
    }

    /// Whether the object is joined to another one.
    pub fn is_linked(&self, id: ObjectId) -> bool {
        self.body_of(id)
            .is_some_and(|b| self.physics.impulse_joints_with(b).next().is_some())
    }

    /// Carries the linked object `id` (body `body`, grasped at its current pose) so that it ends
    /// over `target` (the release pose the exact carry would give; only its x, y are used) and
    /// comes down there. Returns the pose at release.
    pub(super) fn carry_linked(
        &mut self,
        id: ObjectId,
        body: RigidBodyHandle,
        target: &RPose,
    ) -> RPose {
        let Some(start) = self.physics.bodies.get(body).map(|b| *b.position()) else {
            return *target;
        };
        if let Some(b) = self.physics.bodies.get_mut(body) {
            b.set_body_type(RigidBodyType::KinematicPositionBased, true);
        }
        let mut pose = start;
        let vstep = VERTICAL_SPEED * TIME_STEP;
        // Up.
        let top = start.translation.z + ROPE_LIFT;
        while pose.translation.z < top {
            pose.translation.z = (pose.translation.z + vstep).min(top);
            self.move_kinematic(body, pose);
        }
        // Across.
        let from = pose.translation;
        let to = Vector::new(target.translation.x, target.translation.y, top);
        let dist = (to - from).length();
        let n = (dist / (CARRY_SPEED * TIME_STEP)).ceil() as usize;
        for k in 1..=n {
            pose.translation = from + (to - from) * (k as f32 / n as f32);
            self.move_kinematic(body, pose);
        }
        // Down until it touches something.
        let drop = self.drop_distance(id, &pose);
        let bottom = pose.translation.z - drop;
        while pose.translation.z > bottom {
            pose.translation.z = (pose.translation.z - vstep).max(bottom);
            self.move_kinematic(body, pose);
        }
        if let Some(b) = self.physics.bodies.get_mut(body) {
            b.set_body_type(RigidBodyType::Dynamic, true);
            b.set_linvel(Vector::ZERO, true);
            b.set_angvel(Vector::ZERO, true);
        }
        pose
    }

    fn move_kinematic(&mut self, body: RigidBodyHandle, to: RPose) {
        if let Some(b) = self.physics.bodies.get_mut(body) {
            b.set_next_kinematic_position(to);
        }
        self.step();
    }
}
