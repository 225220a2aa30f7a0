//! A capture folder: `cameras.json` (a [`CameraSet`]) and, for each camera, `<name>-color.png`
//! (8-bit RGB) and either `<name>-depth.png` (16-bit grayscale, millimetres) or
//! `<name>-depth.npy` (2-D float32 metres), all of the camera's `image_size`.

use super::config::{Camera, CameraSet};
use super::error::CameraError;
use super::fusion::{fuse, DepthImage, Frame, FusedMaps};
use super::npy::read_npy_f32;
use crate::vocab::Observation;
use std::path::{Path, PathBuf};

/// The camera set file of a capture folder.
pub const CAMERAS_FILE: &str = "cameras.json";

/// A capture folder read into memory: the camera set and one frame per camera, in its order.
#[derive(Debug, Clone, PartialEq)]
pub struct Capture {
    pub set: CameraSet,
    pub frames: Vec<Frame>,
}

/// The files one camera's images are read from.
#[derive(Debug, Clone, PartialEq)]
pub struct CameraFiles {
    pub color: PathBuf,
    pub depth_png: PathBuf,
    pub depth_npy: PathBuf,
}

impl CameraFiles {
    pub fn of(dir: &Path, camera: &str) -> Self {
        Self {
            color: dir.join(format!("{camera}-color.png")),
            depth_png: dir.join(format!("{camera}-depth.png")),
            depth_npy: dir.join(format!("{camera}-depth.npy")),
        }
    }
}

impl Capture {
    /// Reads `dir/cameras.json` and every camera's images, checking them against the set.
    pub fn read(dir: &Path) -> Result<Self, CameraError> {
        if !dir.is_dir() {
            return Err(CameraError::Read {
                path: dir.to_path_buf(),
                source: std::io::Error::new(
                    std::io::ErrorKind::NotFound,
                    "not a folder (a capture folder holds cameras.json and the images)",
                ),
            });
        }
        let set = CameraSet::read(&dir.join(CAMERAS_FILE))?;
        let frames = set
            .cameras
            .iter()
            .map(|cam| read_frame(dir, cam))
            .collect::<Result<_, _>>()?;
        Ok(Self { set, frames })
    }

    /// The fused maps over the set's bounds.
    pub fn fuse(&self) -> Result<FusedMaps, CameraError> {
        fuse(&self.set, &self.frames)
    }

    /// The fused agent observation (the set must cover CLIPort's observation grid).
    pub fn observation(&self) -> Result<Observation, CameraError> {
        self.fuse()?.into_observation(&self.set)
    }
}

/// Reads and fuses the capture folder `dir` into the agent's observation.
pub fn fuse_capture(dir: &Path) -> Result<Observation, CameraError> {
    Capture::read(dir)?.observation()
}

fn read_frame(dir: &Path, cam: &Camera) -> Result<Frame, CameraError> {
    let files = CameraFiles::of(dir, &cam.name);
    let (has_color, has_png, has_npy) = (
        files.color.exists(),
        files.depth_png.exists(),
        files.depth_npy.exists(),
    );
    let missing = |detail: String| CameraError::MissingImage {
        camera: cam.name.clone(),
        detail,
    };
    if !has_color && !has_png && !has_npy {
        return Err(missing(format!(
            "listed in {CAMERAS_FILE} but the folder holds none of its images: expected `{}` \
             and `{}` (or `{}`)",
            files.color.display(),
            files.depth_png.display(),
            files.depth_npy.display()
        )));
    }
    if !has_color {
        return Err(missing(format!(
            "the colour image `{}` is missing",
            files.color.display()
        )));
    }
    let depth = match (has_png, has_npy) {
        (false, false) => {
            return Err(missing(format!(
                "the depth image is missing: expected `{}` (uint16 millimetres) or `{}` \
                 (float32 metres)",
                files.depth_png.display(),
                files.depth_npy.display()
            )))
        }
        (true, true) => {
            return Err(missing(format!(
                "both `{}` and `{}` are present; keep one depth image",
                files.depth_png.display(),
                files.depth_npy.display()
            )))
        }
        (true, false) => read_depth_png(&files.depth_png, cam)?,
        (false, true) => read_depth_npy(&files.depth_npy, cam)?,
    };
    let color = read_color_png(&files.color, cam)?;
    Ok(Frame { color, depth })
}

fn image_error(path: &Path, detail: impl Into<String>) -> CameraError {
    CameraError::Image {
        path: path.to_path_buf(),
        detail: detail.into(),
    }
}

fn decode_png(path: &Path) -> Result<image::DynamicImage, CameraError> {
    let bytes = std::fs::read(path).map_err(|source| CameraError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    image::load_from_memory_with_format(&bytes, image::ImageFormat::Png)
        .map_err(|e| image_error(path, format!("not a readable PNG: {e}")))
}

fn check_size(path: &Path, cam: &Camera, (w, h): (u32, u32)) -> Result<(), CameraError> {
    let [want_h, want_w] = cam.image_size;
    if (h as usize, w as usize) != (want_h, want_w) {
        return Err(image_error(
            path,
            format!(
                "the image is {w}×{h} (width×height), but {CAMERAS_FILE} gives camera `{}` \
                 image_size [{want_h}, {want_w}] ([height, width])",
                cam.name
            ),
        ));
    }
    Ok(())
}

fn read_color_png(path: &Path, cam: &Camera) -> Result<Vec<u8>, CameraError> {
    let img = decode_png(path)?;
    check_size(path, cam, (img.width(), img.height()))?;
    match img {
        image::DynamicImage::ImageRgb8(rgb) => Ok(rgb.into_raw()),
        // The alpha channel of an RGBA capture is dropped.
        image::DynamicImage::ImageRgba8(rgba) => {
            Ok(rgba.pixels().flat_map(|p| [p[0], p[1], p[2]]).collect())
        }
        other => Err(image_error(
            path,
            format!(
                "a colour image must be 8-bit RGB, this one is {:?}",
                other.color()
            ),
        )),
    }
}

fn read_depth_png(path: &Path, cam: &Camera) -> Result<DepthImage, CameraError> {
    let img = decode_png(path)?;
    check_size(path, cam, (img.width(), img.height()))?;
    match img {
        image::DynamicImage::ImageLuma16(d) => Ok(DepthImage::Millimetres(d.into_raw())),
        other => Err(image_error(
            path,
            format!(
                "a depth PNG must be 16-bit grayscale in millimetres, this one is {:?}",
                other.color()
            ),
        )),
    }
}

fn read_depth_npy(path: &Path, cam: &Camera) -> Result<DepthImage, CameraError> {
    let a = read_npy_f32(path)?;
    check_size(path, cam, (a.cols as u32, a.rows as u32))?;
    if let Some(i) = a.data.iter().position(|v| !(v.is_finite() && *v >= 0.0)) {
        return Err(image_error(
            path,
            format!(
                "depth {} at row {}, column {}: depth must be a finite number of metres ≥ 0 \
                 (0 = no reading)",
                a.data[i],
                i / a.cols,
                i % a.cols
            ),
        ));
    }
    Ok(DepthImage::Metres(a.data))
}
