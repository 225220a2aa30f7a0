//! RGB-D cameras in: fusing real or rendered RGB-D captures into CLIPort's top-down
//! observation, following the original's rules ([`fusion`]).
//!
//! A capture folder holds `cameras.json` (a [`CameraSet`]: bounds, pixel size, and per camera
//! its name, image size, intrinsics and pose) and, per camera, `<name>-color.png` (8-bit RGB)
//! and `<name>-depth.png` (16-bit millimetres) or `<name>-depth.npy` (float32 metres). The
//! original benchmark's three D415 cameras ship as `cameras/ravens-d415.json`
//! ([`CameraSet::ravens_d415`]). [`write_capture`] writes such a folder (the simulator's own
//! camera renders, `crate::render::CameraRig`, are saved this way).
//!
//! ```no_run
//! let obs = cliport::cameras::fuse_capture(std::path::Path::new("capture"))?;
//! assert_eq!(obs.height.len(), 320 * 160);
//! # Ok::<(), cliport::cameras::CameraError>(())
//! ```

mod capture;
mod capture_write;
mod config;
mod error;
mod fusion;
mod npy;
mod observation_file;

pub use capture::{fuse_capture, CameraFiles, Capture, CAMERAS_FILE};
pub use capture_write::{depth_millimetres, write_capture};
pub use config::{Camera, CameraSet, QUATERNION_TOLERANCE, RAVENS_D415_JSON};
pub use error::CameraError;
pub(crate) use fusion::fuse_checked;
pub use fusion::{
    cell_of, check_frames, check_observation_grid, fuse, in_bounds, DepthImage, Frame, FusedMaps,
};
pub use npy::{npy_f32_bytes, parse_npy_f32, read_npy_f32, NpyF32};
pub use observation_file::{observation_bytes, read_observation, write_observation};
