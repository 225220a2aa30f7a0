//! PLACEHOLDER until the `sim` branch lands: the World contract of HELPERS.md, without physics.
//! Replaced wholesale by the sim helper's module on merge.

use crate::agent::Pose;
use crate::render::{Observation, OBS_H, OBS_W};

#[derive(Clone, Copy, PartialEq, Eq, Hash, Debug)]
pub struct ObjectId(pub usize);

#[derive(Debug, Clone, Default)]
pub struct SettleOutcome;

#[derive(Debug, Clone, Default)]
pub struct PrimitiveOutcome;

#[derive(Default)]
pub struct World {
    poses: Vec<Option<Pose>>,
}

impl World {
    pub fn new() -> Self {
        Self::default()
    }
    fn push(&mut self, pose: Pose) -> ObjectId {
        self.poses.push(Some(pose));
        ObjectId(self.poses.len() - 1)
    }
    pub fn add_block(
        &mut self,
        _size: [f64; 3],
        pose: Pose,
        _color: [u8; 3],
        _mass: f64,
    ) -> ObjectId {
        self.push(pose)
    }
    pub fn add_fixed_cuboid(&mut self, _size: [f64; 3], pose: Pose, _color: [u8; 3]) -> ObjectId {
        self.push(pose)
    }
    pub fn add_container(&mut self, _size: [f64; 3], pose: Pose, _color: [u8; 3]) -> ObjectId {
        self.push(pose)
    }
    pub fn add_bowl(&mut self, pose: Pose, _color: [u8; 3]) -> ObjectId {
        self.push(pose)
    }
    pub fn add_fixed_bowl(&mut self, pose: Pose, _color: [u8; 3]) -> ObjectId {
        self.push(pose)
    }
    pub fn add_kit_shape(
        &mut self,
        _shape: usize,
        _scale: [f64; 3],
        pose: Pose,
        _color: [u8; 3],
        _fixed: bool,
    ) -> ObjectId {
        self.push(pose)
    }
    pub fn remove(&mut self, id: ObjectId) {
        self.poses[id.0] = None;
    }
    pub fn pose(&self, id: ObjectId) -> Pose {
        self.poses[id.0].unwrap_or(Pose::from_yaw([0.0; 3], 0.0))
    }
    pub fn settle(&mut self) -> SettleOutcome {
        SettleOutcome
    }
    pub fn pick_place(&mut self, _pick: &Pose, _place: &Pose) -> PrimitiveOutcome {
        PrimitiveOutcome
    }
    pub fn observe(&self) -> Observation {
        Observation::empty()
    }
    pub fn segmentation(&self) -> Vec<Option<ObjectId>> {
        vec![None; OBS_H * OBS_W]
    }
}
