//! One perspective RGB-D camera's view of a scene: the scene's triangles ([`SceneMesh`]) moved
//! into the camera frame (the camera's rotation is camera-to-world, so a world point p sits at
//! Rᵀ(p − t)), rasterized with the camera's intrinsics and depth range ([`Raster`]). The
//! colour image shows the same colours as the top-down maps; the depth image is metres along
//! the optical axis (0 where nothing was seen), what [`crate::cameras::fuse`] back-projects.

use super::mesh::SceneMesh;
use super::raster::{Pinhole, Raster, Vertex};
use crate::cameras::{Camera, DepthImage, Frame};

/// Where a pixel's ray goes, from the pixel's corner (column, row), as in the original's
/// renders: fitted on the original's D415 depth images of `tests/fixtures/cameras` (the table
/// plane's depth along the rows puts the ray one pixel below the row's index, which is what
/// pybullet's software renderer gives when it samples integer window coordinates and flips
/// the rows; see `tests/cameras_sim.rs`).
pub const PIXEL_SAMPLE: [f32; 2] = [0.0, 1.0];

/// The camera's pinhole model and depth range, in the rasterizer's terms.
pub fn pinhole(cam: &Camera) -> Pinhole {
    let (fx, fy, cx, cy) = cam.focal_and_centre();
    Pinhole {
        fx: fx as f32,
        fy: fy as f32,
        cx: cx as f32,
        cy: cy as f32,
        near: cam.zrange[0].max(1e-4) as f32,
        far: cam.zrange[1] as f32,
        sample: PIXEL_SAMPLE,
    }
}

/// Renders `mesh` as `cam` sees it: the colour image (HWC RGB) and the depth image
/// ([`DepthImage::Metres`]) of the camera's image size.
pub fn render_camera(mesh: &SceneMesh, cam: &Camera) -> Frame {
    render_camera_with(mesh, cam, pinhole(cam))
}

/// [`render_camera`] with another pinhole model (e.g. another [`Pinhole::sample`]) than the
/// camera's own [`pinhole`].
pub fn render_camera_with(mesh: &SceneMesh, cam: &Camera, model: Pinhole) -> Frame {
    let [h, w] = cam.image_size;
    let mut raster = Raster::new(w, h, model);
    // World → camera: Rᵀ(p − t).
    let rt = cam.rotation().transpose();
    let t = cam.translation();
    let to_cam = |p: [f32; 3]| -> [f32; 3] {
        let d = nalgebra::Vector3::new(
            f64::from(p[0]) - t.x,
            f64::from(p[1]) - t.y,
            f64::from(p[2]) - t.z,
        );
        let c = rt * d;
        [c.x as f32, c.y as f32, c.z as f32]
    };
    for tri in &mesh.triangles {
        let v = |i: usize| Vertex {
            p: to_cam(tri.world[i]),
            local: tri.local[i],
        };
        let corners = [v(0), v(1), v(2)];
        match tri.mask {
            Some(m) => {
                let index = &mesh.masks[m];
                let inside = |x: f32, y: f32| index.inside(x, y);
                raster.triangle(corners, tri.color, Some(&inside));
            }
            None => raster.triangle(corners, tri.color, None),
        }
    }
    let (color, depth) = raster.finish();
    Frame {
        color,
        depth: DepthImage::Metres(depth),
    }
}
