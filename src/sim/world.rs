//! The tabletop world: rapier bodies for the table and every object, settling (§5.4), and the
//! the visual parts the renderer draws (the render layer's `WorldView`).

use super::assets::{self, AssetGeometry};
use super::visual::{SceneItem, VisualPart};
use crate::vocab::Pose;
use rapier3d::math::{Pose as RPose, Rotation, Vector};
use rapier3d::prelude::{
    CoefficientCombineRule, ColliderBuilder, ColliderHandle, PhysicsWorld, RigidBodyBuilder,
    RigidBodyHandle,
};

/// Gravity (spec §1).
pub const GRAVITY: f32 = -9.8;
/// Simulation time step. Larger than the original's 1/480 s: motions are computed exactly
/// (see [`super::suction`]), physics only settles objects, for which 1/240 s is stable.
pub const TIME_STEP: f32 = 1.0 / 240.0;
/// An object is at rest below this linear speed (spec §5.4).
pub const REST_SPEED: f32 = 0.005;
/// Settling gives up after this many steps (5 simulated seconds).
pub const SETTLE_BUDGET: usize = 1200;
/// Settling takes at least this many steps, so that objects placed at rest start falling first.
pub const SETTLE_MIN_STEPS: usize = 3;
/// After a release, physics runs at least this long (0.25 s) before the rest check, as the
/// original's tool retreat does; an object released over an edge has begun to tip by then.
pub const RELEASE_MIN_STEPS: usize = 60;
/// Top of the oracle / task workspace (spec §1), used by the expert's map and the segmentation (`render::WorldView`).
pub const TASK_Z_MAX: f32 = 0.30;
/// Top of the observation workspace (spec §1).
pub const OBS_Z_MAX: f32 = 0.28;

/// Index of an object in its [`World`]; never reused after [`World::remove`].
#[derive(Clone, Copy, PartialEq, Eq, Hash, Debug, PartialOrd, Ord)]
pub struct ObjectId(pub usize);

/// What an object is (its geometry as it was created).
#[derive(Debug, Clone, PartialEq)]
pub enum ObjectKind {
    /// A rigid cuboid (stacking block, template box) of full extents `size`.
    Block { size: [f64; 3] },
    /// A static cuboid.
    FixedCuboid { size: [f64; 3] },
    /// The brown box: an open box of five thin static cuboids.
    Container { size: [f64; 3] },
    /// A bowl (rigid unless `fixed`).
    Bowl,
    /// A kitting piece of outline `shape` (Appendix B) at mesh `scale`.
    KitShape { shape: usize, scale: [f64; 3] },
    /// A static stand of three coloured plates (pyramid or hanoi stand).
    Stand,
    /// A hanoi ring of outer radius `outer_radius`.
    Ring { outer_radius: f64 },
    /// A visual-only square outline of outer side `size` (a zone); nothing collides with it.
    Zone { size: f64 },
    /// A visual-only marker (align-rope's three-sided square).
    Marker,
    /// A rope bead (a 1 cm cube joined to its neighbours).
    Bead,
}

#[derive(Debug, Clone)]
pub(super) struct Object {
    pub body: RigidBodyHandle,
    pub collider: ColliderHandle,
    pub kind: ObjectKind,
    pub fixed: bool,
    pub color: [u8; 3],
    pub visuals: Vec<VisualPart>,
}

/// Requests the simulator cannot carry out.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    #[error(
        "unknown kitting shape {index}: shapes are numbered 0..{}",
        super::KIT_SHAPE_COUNT
    )]
    UnknownShape { index: usize },
    #[error("kitting shape scale {scale:?} must be positive on every axis (default [0.003, 0.003, 0.001])")]
    BadScale { scale: [f64; 3] },
}

/// How a settle ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SettleOutcome {
    /// Physics steps taken.
    pub steps: usize,
    /// Every rigid object came to rest (false: the step budget ran out first).
    pub settled: bool,
}

/// The simulated tabletop (spec §1): a table whose top is the plane z = 0, rigid and fixed
/// objects on it, and a suction tool acting through [`World::pick_place`].
pub struct World {
    pub(super) physics: PhysicsWorld,
    pub(super) objects: Vec<Option<Object>>,
    /// Set when bodies were added, removed or moved outside a physics step, so that scene
    /// queries must refresh the broad phase first.
    pub(super) dirty: bool,
    /// Physics steps taken since creation.
    pub(super) steps: u64,
    /// Pose of the suction tip.
    pub(super) tool: RPose,
}

impl Default for World {
    fn default() -> Self {
        Self::new()
    }
}

pub(super) fn to_rapier(p: &Pose) -> RPose {
    let [x, y, z, w] = p.rotation;
    let q = Rotation::from_xyzw(x as f32, y as f32, z as f32, w as f32);
    let q = if q.length_squared() > 0.0 {
        q.normalize()
    } else {
        Rotation::IDENTITY
    };
    RPose::from_parts(
        Vector::new(
            p.position[0] as f32,
            p.position[1] as f32,
            p.position[2] as f32,
        ),
        q,
    )
}

pub(super) fn from_rapier(p: &RPose) -> Pose {
    let t = p.translation;
    let q = p.rotation;
    Pose {
        position: [t.x as f64, t.y as f64, t.z as f64],
        rotation: [q.x as f64, q.y as f64, q.z as f64, q.w as f64],
    }
}

impl World {
    /// An empty table.
    pub fn new() -> Self {
        let mut physics = PhysicsWorld::new();
        physics.gravity = Vector::new(0.0, 0.0, GRAVITY);
        let ip = &mut physics.integration_parameters;
        ip.dt = TIME_STEP;
        // Centimetre-sized objects: allowed penetration 0.1 mm, prediction 0.4 mm.
        ip.length_unit = 0.02;
        ip.num_solver_iterations = 4;
        // The table: a large static slab whose top face is z = 0.
        physics.insert(
            RigidBodyBuilder::fixed().translation(Vector::new(0.5, 0.0, -0.5)),
            ColliderBuilder::cuboid(5.0, 5.0, 0.5)
                .friction(1.0)
                .friction_combine_rule(CoefficientCombineRule::Multiply)
                .restitution(0.0),
        );
        Self {
            physics,
            objects: Vec::new(),
            dirty: true,
            steps: 0,
            tool: RPose::translation(0.487, 0.109, 0.31),
        }
    }

    fn insert(
        &mut self,
        kind: ObjectKind,
        geometry: AssetGeometry,
        pose: Pose,
        color: [u8; 3],
        mass: Option<f64>,
    ) -> ObjectId {
        let body = match mass {
            Some(_) => RigidBodyBuilder::dynamic(),
            None => RigidBodyBuilder::fixed(),
        }
        .pose(to_rapier(&pose));
        let mut collider = ColliderBuilder::new(geometry.shape.clone())
            .friction(geometry.friction)
            .friction_combine_rule(CoefficientCombineRule::Multiply)
            .restitution(0.0);
        if let Some(m) = mass {
            collider = collider.mass_properties(assets::mass_properties(
                &geometry.shape,
                m as f32,
                geometry.center_of_mass,
            ));
        }
        let (body, collider) = self.physics.insert(body, collider);
        if let Some(b) = self.physics.bodies.get_mut(body) {
            let act = b.activation_mut();
            act.time_until_sleep = 0.1;
        }
        let id = ObjectId(self.objects.len());
        self.objects.push(Some(Object {
            body,
            collider,
            kind,
            fixed: mass.is_none(),
            color,
            visuals: geometry.visuals,
        }));
        self.dirty = true;
        id
    }

    /// A rigid (pickable) cuboid of full extents `size` — blocks and boxes.
    pub fn add_block(&mut self, size: [f64; 3], pose: Pose, color: [u8; 3], mass: f64) -> ObjectId {
        let g = assets::cuboid(size, color, 1.0);
        self.insert(ObjectKind::Block { size }, g, pose, color, Some(mass))
    }

    /// [`Self::add_block`] with its own friction coefficient (the small pile blocks: 0.5).
    pub fn add_block_with_friction(
        &mut self,
        size: [f64; 3],
        pose: Pose,
        color: [u8; 3],
        mass: f64,
        friction: f32,
    ) -> ObjectId {
        let g = assets::cuboid(size, color, friction);
        self.insert(ObjectKind::Block { size }, g, pose, color, Some(mass))
    }

    /// A static cuboid of full extents `size`.
    pub fn add_fixed_cuboid(&mut self, size: [f64; 3], pose: Pose, color: [u8; 3]) -> ObjectId {
        let g = assets::cuboid(size, color, 1.0);
        self.insert(ObjectKind::FixedCuboid { size }, g, pose, color, None)
    }

    /// The brown box of outer size `size` (static; origin at its centre, so `pose.z = size.z/2`
    /// puts its floor on the table).
    pub fn add_container(&mut self, size: [f64; 3], pose: Pose, color: [u8; 3]) -> ObjectId {
        let g = assets::container(size, color);
        self.insert(ObjectKind::Container { size }, g, pose, color, None)
    }

    /// A rigid bowl (mass 0.1) at `pose` (its origin, spec §10: the dish centre is offset).
    pub fn add_bowl(&mut self, pose: Pose, color: [u8; 3]) -> ObjectId {
        self.insert(
            ObjectKind::Bowl,
            assets::bowl(color),
            pose,
            color,
            Some(0.1),
        )
    }

    /// A static bowl (the target bowls of put-block-in-bowl).
    pub fn add_fixed_bowl(&mut self, pose: Pose, color: [u8; 3]) -> ObjectId {
        self.insert(ObjectKind::Bowl, assets::bowl(color), pose, color, None)
    }

    /// [`Self::add_kit_shape`] that refuses a shape index outside 0..20 or a non-positive scale.
    pub fn try_add_kit_shape(
        &mut self,
        shape: usize,
        scale: [f64; 3],
        pose: Pose,
        color: [u8; 3],
        fixed: bool,
    ) -> Result<ObjectId, SimError> {
        if shape >= super::KIT_SHAPE_COUNT {
            return Err(SimError::UnknownShape { index: shape });
        }
        if scale.iter().any(|s| s.is_nan() || *s <= 0.0) {
            return Err(SimError::BadScale { scale });
        }
        Ok(self.add_kit_shape(shape, scale, pose, color, fixed))
    }

    /// A kitting piece of outline `shape` (0..20, Appendix B) at the original's mesh `scale`
    /// ([`assets::KIT_DEFAULT_SCALE`] = Appendix sizes, 2 cm thick); origin at the bottom face.
    /// Rigid (mass 0.1) unless `fixed`. A shape index out of range is clamped to 19 and a
    /// non-positive scale made tiny; [`Self::try_add_kit_shape`] reports them instead.
    pub fn add_kit_shape(
        &mut self,
        shape: usize,
        scale: [f64; 3],
        pose: Pose,
        color: [u8; 3],
        fixed: bool,
    ) -> ObjectId {
        let shape = shape.min(super::KIT_SHAPE_COUNT - 1);
        let scale = scale.map(|s| if s > 0.0 { s } else { 1e-4 });
        let g = assets::kit_shape(shape, scale, color)
            .unwrap_or_else(|| assets::cuboid([0.04, 0.04, 0.02], color, 1.0));
        let mass = if fixed { None } else { Some(0.1) };
        self.insert(ObjectKind::KitShape { shape, scale }, g, pose, color, mass)
    }

    /// The static pyramid stand (three plates along its local y; origin at the middle plate).
    pub fn add_pyramid_stand(&mut self, pose: Pose) -> ObjectId {
        let g = assets::pyramid_stand();
        self.insert(ObjectKind::Stand, g, pose, assets::STAND_COLORS[1], None)
    }

    /// The static hanoi stand (three plates with rods along its local y).
    pub fn add_hanoi_stand(&mut self, pose: Pose) -> ObjectId {
        let g = assets::hanoi_stand();
        self.insert(ObjectKind::Stand, g, pose, assets::STAND_COLORS[1], None)
    }

    /// Hanoi ring `index` (0 smallest … 2 largest), rigid, mass 0.1; origin at its centre.
    pub fn add_ring(&mut self, index: usize, pose: Pose, color: [u8; 3]) -> ObjectId {
        let index = index.min(assets::RING_OUTER.len() - 1);
        let g = assets::hanoi_ring(index, color);
        let outer_radius = assets::RING_OUTER[index];
        self.insert(ObjectKind::Ring { outer_radius }, g, pose, color, Some(0.1))
    }

    /// A visual-only square outline (outer side `size`, border `border`, 1 mm tall) centred on
    /// `pose`: rendered and segmented like any object, but a sensor for physics and the tools.
    pub fn add_zone_marker(
        &mut self,
        size: f64,
        border: f64,
        pose: Pose,
        color: [u8; 3],
    ) -> ObjectId {
        let g = assets::zone_square(size, border, color);
        self.insert_marker(ObjectKind::Zone { size }, g, pose, color)
    }

    /// align-rope's visual-only three-sided square of side `side` centred on `pose`.
    pub fn add_rope_square(&mut self, side: f64, pose: Pose, color: [u8; 3]) -> ObjectId {
        let g = assets::rope_square(side, color);
        self.insert_marker(ObjectKind::Marker, g, pose, color)
    }

    /// A static sensor with the geometry's visuals (seen by renders, ignored by physics).
    fn insert_marker(
        &mut self,
        kind: ObjectKind,
        g: AssetGeometry,
        pose: Pose,
        color: [u8; 3],
    ) -> ObjectId {
        let body = RigidBodyBuilder::fixed().pose(to_rapier(&pose));
        let collider = ColliderBuilder::new(g.shape.clone()).sensor(true);
        let (body, collider) = self.physics.insert(body, collider);
        let id = ObjectId(self.objects.len());
        self.objects.push(Some(Object {
            body,
            collider,
            kind,
            fixed: true,
            color,
            visuals: g.visuals,
        }));
        self.dirty = true;
        id
    }

    /// A rigid rope bead (mass `mass`) at `pose`.
    pub(super) fn add_bead(&mut self, pose: Pose, color: [u8; 3], mass: f64) -> ObjectId {
        let g = assets::rope_bead(color);
        self.insert(ObjectKind::Bead, g, pose, color, Some(mass))
    }

    /// The rapier body of an object (for joints).
    pub(super) fn body_of(&self, id: ObjectId) -> Option<RigidBodyHandle> {
        self.object(id).map(|o| o.body)
    }

    /// Removes an object (no effect if already removed).
    pub fn remove(&mut self, id: ObjectId) {
        if let Some(slot) = self.objects.get_mut(id.0) {
            if let Some(obj) = slot.take() {
                self.physics.remove_body_with_colliders(obj.body, true);
                self.dirty = true;
            }
        }
    }

    pub(super) fn object(&self, id: ObjectId) -> Option<&Object> {
        self.objects.get(id.0).and_then(|o| o.as_ref())
    }

    /// Ids of the objects present, in creation order.
    pub fn objects(&self) -> Vec<ObjectId> {
        (0..self.objects.len())
            .filter(|&i| self.objects[i].is_some())
            .map(ObjectId)
            .collect()
    }

    /// Whether `id` exists.
    pub fn contains(&self, id: ObjectId) -> bool {
        self.object(id).is_some()
    }

    /// The object's kind, if it exists.
    pub fn kind(&self, id: ObjectId) -> Option<&ObjectKind> {
        self.object(id).map(|o| &o.kind)
    }

    /// Whether the object is static (cannot be picked).
    pub fn is_fixed(&self, id: ObjectId) -> bool {
        self.object(id).is_some_and(|o| o.fixed)
    }

    /// The object's albedo (0..255).
    pub fn color(&self, id: ObjectId) -> Option<[u8; 3]> {
        self.object(id).map(|o| o.color)
    }

    /// World pose of the object's frame (the pose it was created with, moved by physics;
    /// for every kind except the bowl this is also its centre-of-mass frame). A removed object
    /// reports the identity pose at the origin.
    pub fn pose(&self, id: ObjectId) -> Pose {
        self.object(id)
            .and_then(|o| self.physics.bodies.get(o.body))
            .map(|b| from_rapier(b.position()))
            .unwrap_or(Pose {
                position: [0.0; 3],
                rotation: [0.0, 0.0, 0.0, 1.0],
            })
    }

    /// Teleports an object (velocities zeroed); for scene construction.
    pub fn set_pose(&mut self, id: ObjectId, pose: Pose) {
        if let Some(body) = self.object(id).map(|o| o.body) {
            if let Some(b) = self.physics.bodies.get_mut(body) {
                b.set_position(to_rapier(&pose), true);
                b.set_linvel(Vector::ZERO, true);
                b.set_angvel(Vector::ZERO, true);
                self.dirty = true;
            }
        }
    }

    /// Linear speed of a rigid object (0 for fixed or removed ones).
    pub fn speed(&self, id: ObjectId) -> f64 {
        self.object(id)
            .and_then(|o| self.physics.bodies.get(o.body))
            .map_or(0.0, |b| b.linvel().length() as f64)
    }

    /// Total physics steps taken so far.
    pub fn steps_taken(&self) -> u64 {
        self.steps
    }

    /// One physics step.
    pub fn step(&mut self) {
        self.physics.step();
        self.steps += 1;
        self.dirty = false;
    }

    /// Steps until every rigid object moves slower than [`REST_SPEED`] (spec §5.4), at least
    /// [`SETTLE_MIN_STEPS`] and at most [`SETTLE_BUDGET`] steps.
    pub fn settle(&mut self) -> SettleOutcome {
        self.settle_with_budget(SETTLE_BUDGET)
    }

    /// [`Self::settle`] with a custom step budget.
    pub fn settle_with_budget(&mut self, budget: usize) -> SettleOutcome {
        self.settle_between(SETTLE_MIN_STEPS, budget)
    }

    /// Settles taking at least `min_steps` and at most `budget` steps.
    pub fn settle_between(&mut self, min_steps: usize, budget: usize) -> SettleOutcome {
        let mut steps = 0;
        while steps < budget {
            self.step();
            steps += 1;
            if steps >= min_steps && self.at_rest() {
                return SettleOutcome {
                    steps,
                    settled: true,
                };
            }
        }
        SettleOutcome {
            steps,
            settled: self.at_rest(),
        }
    }

    fn at_rest(&self) -> bool {
        self.objects.iter().flatten().filter(|o| !o.fixed).all(|o| {
            self.physics
                .bodies
                .get(o.body)
                .is_none_or(|b| b.is_sleeping() || b.linvel().length() < REST_SPEED)
        })
    }

    /// Refreshes the broad phase after bodies changed outside a step.
    pub(super) fn refresh(&mut self) {
        if self.dirty {
            self.physics.detect_collisions(&(), &());
            self.dirty = false;
        }
    }

    /// What the renderer sees: every object's pose and visual parts, keyed by its index
    /// (an [`ObjectId`]'s number).
    pub fn scene_items(&self) -> impl Iterator<Item = SceneItem<'_>> + '_ {
        self.objects.iter().enumerate().filter_map(move |(i, o)| {
            let o = o.as_ref()?;
            let b = self.physics.bodies.get(o.body)?;
            Some(SceneItem {
                key: i,
                pose: *b.position(),
                parts: &o.visuals,
            })
        })
    }

    /// Object owning the collider, if any (the table has none).
    pub(super) fn object_of_collider(&self, c: ColliderHandle) -> Option<ObjectId> {
        self.objects
            .iter()
            .position(|o| o.as_ref().is_some_and(|o| o.collider == c))
            .map(ObjectId)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn world_can_move_between_threads() {
        fn assert_send<T: Send>() {}
        assert_send::<World>();
    }

    #[test]
    fn bad_kit_shapes_are_reported() {
        let mut w = World::new();
        let pose = Pose::from_yaw([0.5, 0.0, 0.0], 0.0);
        let e = w.try_add_kit_shape(20, assets::KIT_DEFAULT_SCALE, pose, [0; 3], false);
        assert_eq!(e, Err(SimError::UnknownShape { index: 20 }));
        let e = w.try_add_kit_shape(3, [0.003, 0.0, 0.001], pose, [0; 3], false);
        assert!(matches!(e, Err(SimError::BadScale { .. })));
        assert!(w
            .try_add_kit_shape(3, assets::KIT_DEFAULT_SCALE, pose, [0; 3], true)
            .is_ok());
        assert!(w.is_fixed(ObjectId(0)));
    }
}
