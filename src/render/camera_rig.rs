//! A camera rig over the simulated tabletop: a camera set checked once (valid, fusing the
//! agent's observation grid), whose cameras render a world ([`render_camera`]) and whose
//! frames fuse by the original's rules into the agent's observation — the simulated
//! counterpart of a real RGB-D capture.

use super::camera::render_camera;
use super::mesh::SceneMesh;
use crate::cameras::{
    check_frames, check_observation_grid, fuse_checked, write_capture, CameraError, CameraSet,
    Frame,
};
use crate::sim::World;
use crate::vocab::Observation;

/// A checked camera set that renders and fuses worlds.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraRig {
    set: CameraSet,
}

impl CameraRig {
    /// A rig of `set`, which must be valid and fuse CLIPort's observation bounds at its pixel
    /// size (320 × 160 cells).
    pub fn new(set: CameraSet) -> Result<Self, CameraError> {
        set.validate().map_err(|detail| CameraError::Config {
            origin: "given camera set".into(),
            detail,
        })?;
        check_observation_grid(&set)?;
        Ok(Self { set })
    }

    /// The original benchmark's three D415 cameras ([`CameraSet::ravens_d415`]).
    pub fn ravens_d415() -> Self {
        Self {
            set: CameraSet::ravens_d415(),
        }
    }

    pub fn set(&self) -> &CameraSet {
        &self.set
    }

    /// The scene's triangles, shared by the cameras' renders.
    pub fn mesh(&self, world: &World) -> SceneMesh {
        SceneMesh::of(world.scene_items())
    }

    /// Camera `k`'s render of `mesh` (panics if `k` is not a camera of the set).
    pub fn render(&self, mesh: &SceneMesh, k: usize) -> Frame {
        render_camera(mesh, &self.set.cameras[k])
    }

    /// Every camera's render of `world`, in the set's order.
    pub fn frames(&self, world: &World) -> Vec<Frame> {
        let mesh = self.mesh(world);
        (0..self.set.cameras.len())
            .map(|k| self.render(&mesh, k))
            .collect()
    }

    /// The agent's observation fused from `frames` (one per camera, in the set's order, of the
    /// cameras' image sizes, with no NaN or negative depth).
    pub fn fuse(&self, frames: &[Frame]) -> Result<Observation, CameraError> {
        check_frames(&self.set, frames)?;
        Ok(self.fuse_own(frames))
    }

    fn fuse_own(&self, frames: &[Frame]) -> Observation {
        let maps = fuse_checked(&self.set, frames);
        Observation {
            color: maps.color,
            height: maps.height,
        }
    }

    /// The agent's observation of `world` through the cameras: render, then fuse.
    pub fn observe(&self, world: &World) -> Observation {
        self.fuse_own(&self.frames(world))
    }

    /// [`Self::observe`] and the frames it was fused from.
    pub fn observe_with_frames(&self, world: &World) -> (Observation, Vec<Frame>) {
        let frames = self.frames(world);
        (self.fuse_own(&frames), frames)
    }

    /// Writes the frames of `world` as a capture folder `dir` ([`write_capture`]).
    pub fn save(&self, world: &World, dir: &std::path::Path) -> Result<(), CameraError> {
        write_capture(dir, &self.set, &self.frames(world))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cameras::DepthImage;

    #[test]
    fn a_rig_must_fuse_the_observation_grid_and_its_own_frames() {
        let mut set = CameraSet::ravens_d415();
        assert_eq!(
            CameraRig::new(set.clone()).unwrap(),
            CameraRig::ravens_d415()
        );
        set.bounds[0] = [0.2, 0.8];
        let e = CameraRig::new(set).unwrap_err().to_string();
        assert!(e.contains("observation covers"), "{e}");
        let mut set = CameraSet::ravens_d415();
        set.cameras[0].rotation_xyzw = [0.0, 0.0, 0.0, 2.0];
        assert!(matches!(
            CameraRig::new(set),
            Err(CameraError::Config { .. })
        ));

        let rig = CameraRig::ravens_d415();
        let world = World::new();
        let mut frames = rig.frames(&world);
        assert_eq!(frames.len(), 3);
        let bare = rig.fuse(&frames).unwrap();
        // The bare table: every cell seen at the table colour, heights a tenth of a
        // millimetre and up (the drawn table top, raised by the original's sampling).
        assert!(bare.color.chunks(3).all(|c| c == [47, 47, 47]));
        assert!(bare.height.iter().all(|&h| (0.0..0.003).contains(&h)));
        assert_eq!(rig.observe(&world), bare);
        if let DepthImage::Metres(d) = &mut frames[1].depth {
            d[5] = f32::NAN;
        }
        let e = rig.fuse(&frames).unwrap_err().to_string();
        assert!(e.contains("left") && e.contains("NaN"), "{e}");
        frames[2].color.pop();
        assert!(rig.fuse(&frames[..2]).is_err());
    }
}
