//! The suction pick-and-place primitive (spec §5.3) on a kinematic tool.
//!
//! The tool is a point tip (the original's tip collider is 1 mm wide). Motions through free space
//! (lifts at 0.32 m, the transfer, the retreat) cannot touch anything, so they are not simulated:
//! the tool and the held object follow them exactly. The parts that matter are computed
//! exactly against the current scene:
//!
//! 1. descend from the pick pose raised by 0.32 m until the tip touches: a vertical ray cast;
//! 2. attach: a rigid object keeps its pose relative to the tip (grasp offset and any tilt, the
//!    fixed joint of the original); the table or a fixed object activates the tool but holds
//!    nothing, and the action ends there;
//! 3. carry to the place pose (position and yaw) raised by 0.32 m: the held object turns by the
//!    place yaw relative to the pick yaw;
//! 4. descend until the held object touches something: a downward shape cast of the held object;
//! 5. release the object at rest where it touched, retreat, settle (§5.4) with the step budget.
//!
//! No wall clock is involved anywhere (spec §5.2 pitfall).

use super::world::{
    from_rapier, to_rapier, ObjectId, SettleOutcome, World, RELEASE_MIN_STEPS, SETTLE_BUDGET,
};
use crate::vocab::Pose;
use rapier3d::math::{Pose as RPose, Vector};
use rapier3d::parry::bounding_volume::BoundingVolume;
use rapier3d::parry::query::{Ray, ShapeCastOptions};
use rapier3d::prelude::QueryFilter;

/// Height above the pick and place poses where descents start and lifts end (spec §5.3).
pub const LIFT_HEIGHT: f64 = 0.32;

/// What the tip touched when it came down on the pick pose.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Touch {
    /// Nothing below the tip (only possible off the table).
    Nothing,
    /// The table.
    Table,
    /// An object (rigid: now held; fixed: nothing held).
    Object(ObjectId),
}

/// What one pick-and-place did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PrimitiveOutcome {
    pub touched: Touch,
    /// The rigid object the suction held, if any (grasp success, spec §5.1).
    pub picked: Option<ObjectId>,
    /// Where the held object was released (its pose at the moment of release).
    pub released_at: Option<Pose>,
    /// The settle after the action.
    pub settle: SettleOutcome,
}

impl PrimitiveOutcome {
    /// Whether an object was picked and placed.
    pub fn placed(&self) -> bool {
        self.released_at.is_some()
    }
}

impl World {
    /// One suction pick-and-place (spec §5.3). Only the x, y and yaw of `pick` and `place` are
    /// used, plus their z as the start of the descents (raised by [`LIFT_HEIGHT`]); the grasp and
    /// release heights come from contact.
    pub fn pick_place(&mut self, pick: &Pose, place: &Pose) -> PrimitiveOutcome {
        self.refresh();
        let (touched, contact_z) = self.tip_contact(pick);
        let held = match touched {
            Touch::Object(id) if !self.is_fixed(id) => Some(id),
            _ => None,
        };
        let Some(id) = held else {
            // Active but holding nothing: back to prepick, no place (spec §5.3 step 5).
            let settle = self.settle();
            self.tool = to_rapier(pick) * RPose::translation(0.0, 0.0, LIFT_HEIGHT as f32);
            return PrimitiveOutcome {
                touched,
                picked: None,
                released_at: None,
                settle,
            };
        };
        let body_pose = self.object(id).and_then(|o| {
            self.physics
                .bodies
                .get(o.body)
                .map(|b| (o.body, *b.position()))
        });
        let Some((body, obj_pose)) = body_pose else {
            let settle = self.settle();
            return PrimitiveOutcome {
                touched,
                picked: None,
                released_at: None,
                settle,
            };
        };
        // Attach: the object's pose relative to the tip at contact.
        let mut tip_pick = to_rapier(pick);
        tip_pick.translation.z = contact_z;
        let grasp = tip_pick.inverse() * obj_pose;

        // Carry to preplace and descend until the held object touches something.
        let mut tip = to_rapier(place);
        let start_z = (place.position[2] + LIFT_HEIGHT) as f32;
        tip.translation.z = start_z;
        let start = tip * grasp;
        let release = if self.is_linked(id) {
            // A rope bead drags its neighbours: carried through physics (see `rope`).
            self.wake_neighbours(id);
            self.carry_linked(id, body, &start)
        } else {
            let drop = self.drop_distance(id, &start);
            tip.translation.z = start_z - drop;
            let release = tip * grasp;
            self.wake_neighbours(id);
            if let Some(b) = self.physics.bodies.get_mut(body) {
                b.set_position(release, true);
                b.set_linvel(Vector::ZERO, true);
                b.set_angvel(Vector::ZERO, true);
            }
            release
        };
        self.dirty = true;
        // Retreat to postplace and settle.
        self.tool = to_rapier(place) * RPose::translation(0.0, 0.0, LIFT_HEIGHT as f32);
        let settle = self.settle_between(RELEASE_MIN_STEPS, SETTLE_BUDGET);
        PrimitiveOutcome {
            touched,
            picked: Some(id),
            released_at: Some(from_rapier(&release)),
            settle,
        }
    }

    /// Where the tip, descending from `pick` + [`LIFT_HEIGHT`], first touches: what and at which z.
    pub(super) fn tip_contact(&self, pick: &Pose) -> (Touch, f32) {
        let [x, y, z] = pick.position;
        let z0 = (z + LIFT_HEIGHT) as f32;
        let ray = Ray::new(
            Vector::new(x as f32, y as f32, z0),
            Vector::new(0.0, 0.0, -1.0),
        );
        // Markers (zone outlines) are visual only.
        let qp = self
            .physics
            .query_pipeline_with_filter(QueryFilter::default().exclude_sensors());
        match qp.cast_ray(&ray, z0 + 1.0, true) {
            None => (Touch::Nothing, 0.0),
            Some((c, toi)) => {
                let touch = self
                    .object_of_collider(c)
                    .map_or(Touch::Table, Touch::Object);
                (touch, z0 - toi)
            }
        }
    }

    /// How far the held object `id`, starting at `start`, can move straight down before it
    /// touches anything else.
    pub(super) fn drop_distance(&self, id: ObjectId, start: &RPose) -> f32 {
        let Some(obj) = self.object(id) else {
            return 0.0;
        };
        let Some(collider) = self.physics.colliders.get(obj.collider) else {
            return 0.0;
        };
        let filter = QueryFilter::default()
            .exclude_rigid_body(obj.body)
            .exclude_sensors();
        let qp = self.physics.query_pipeline_with_filter(filter);
        let max = start.translation.z + 1.0;
        let opts = ShapeCastOptions::with_max_time_of_impact(max);
        let shape = collider.shape();
        // The collider may be offset from the body frame.
        let shape_pos = *start * *collider.position_wrt_parent().unwrap_or(&RPose::IDENTITY);
        match qp.cast_shape(&shape_pos, Vector::new(0.0, 0.0, -1.0), shape, opts) {
            Some((_, hit)) => hit.time_of_impact,
            None => 0.0,
        }
    }

    /// Wakes the rigid objects near `id` (what rested on or against it must react to its going).
    fn wake_neighbours(&mut self, id: ObjectId) {
        let Some(obj) = self.object(id) else { return };
        let Some(c) = self.physics.colliders.get(obj.collider) else {
            return;
        };
        let aabb = c.compute_aabb().loosened(0.01);
        let mut wake = Vec::new();
        for o in self.objects.iter().flatten() {
            if o.fixed {
                continue;
            }
            if let Some(oc) = self.physics.colliders.get(o.collider) {
                if oc.compute_aabb().intersects(&aabb) {
                    wake.push(o.body);
                }
            }
        }
        for b in wake {
            self.physics.wake_up(b, true);
        }
    }

    /// Pose of the suction tip now (after an action: 0.32 m above the last place or pick).
    pub fn tool_pose(&self) -> Pose {
        from_rapier(&self.tool)
    }
}
