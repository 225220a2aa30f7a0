//! Observations of the tabletop: the top-down colour and height maps (spec `tasks.md` §3),
//! perspective RGB-D camera renders fused into the same maps ([`CameraRig`], chosen by
//! [`ObservationSource`]), pixel ↔ world conversion, and pictures for people.

mod camera;
mod camera_rig;
mod mesh;
mod observation_source;
mod outline_index;
pub mod picture;
mod raster;
mod topdown;
mod view;

pub use camera::{pinhole, render_camera, render_camera_with, PIXEL_SAMPLE};
pub use camera_rig::CameraRig;
pub use mesh::{MeshTriangle, SceneMesh, TABLE_TOP_Z};
pub use observation_source::{ObservationSource, Observer, UnknownObservation};
pub use outline_index::OutlineIndex;
pub use raster::{Pinhole, Raster, Vertex};
pub use topdown::{
    shade, top_down, top_down_with, Background, RaySampling, TopDown, SAMPLE_REACH, SHADING,
    SUBSAMPLES, TABLE_ALBEDO, TABLE_RENDERED,
};
pub use view::WorldView;
