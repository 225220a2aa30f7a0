//! Writing a capture folder: per camera `<name>-color.png` (8-bit RGB) and `<name>-depth.png`
//! (16-bit millimetres, rounded; 0 = no reading), then `cameras.json`, the layout
//! [`super::Capture::read`] and `cliport fuse` / `cliport act` read back.

use super::capture::{CameraFiles, CAMERAS_FILE};
use super::config::CameraSet;
use super::error::CameraError;
use super::fusion::{check_frames, DepthImage, Frame};
use std::path::Path;

/// Depth in metres as the uint16 millimetres of a depth PNG: rounded, clamped to 65.535 m.
pub fn depth_millimetres(depth: &DepthImage) -> Vec<u16> {
    match depth {
        DepthImage::Millimetres(mm) => mm.clone(),
        DepthImage::Metres(m) => m
            .iter()
            .map(|&d| (f64::from(d) * 1e3).round().clamp(0.0, 65535.0) as u16)
            .collect(),
    }
}

fn png_bytes(
    path: &Path,
    write: impl FnOnce(&mut std::io::Cursor<Vec<u8>>) -> image::ImageResult<()>,
) -> Result<Vec<u8>, CameraError> {
    let mut buf = std::io::Cursor::new(Vec::new());
    write(&mut buf).map_err(|e| CameraError::Write {
        path: path.to_path_buf(),
        detail: format!("cannot encode the PNG: {e}"),
    })?;
    Ok(buf.into_inner())
}

/// Writes `frames` (one per camera of `set`, in its order) and `set` as a capture folder `dir`
/// (created if missing). The frames are checked against the set and every PNG is encoded
/// before anything is written; each file is written atomically, `cameras.json` last.
pub fn write_capture(dir: &Path, set: &CameraSet, frames: &[Frame]) -> Result<(), CameraError> {
    set.validate().map_err(|detail| CameraError::Config {
        origin: "given camera set".into(),
        detail,
    })?;
    check_frames(set, frames)?;
    let mut files: Vec<(std::path::PathBuf, Vec<u8>)> = Vec::new();
    for (cam, frame) in set.cameras.iter().zip(frames) {
        let [h, w] = cam.image_size;
        let (w, h) = (w as u32, h as u32);
        let paths = CameraFiles::of(dir, &cam.name);
        let color = image::RgbImage::from_raw(w, h, frame.color.clone());
        let depth = image::ImageBuffer::<image::Luma<u16>, Vec<u16>>::from_raw(
            w,
            h,
            depth_millimetres(&frame.depth),
        );
        let (Some(color), Some(depth)) = (color, depth) else {
            return Err(CameraError::Frame {
                camera: cam.name.clone(),
                detail: "the images do not hold image_size pixels".into(),
            });
        };
        let bytes = png_bytes(&paths.color, |b| color.write_to(b, image::ImageFormat::Png))?;
        files.push((paths.color, bytes));
        let bytes = png_bytes(&paths.depth_png, |b| {
            depth.write_to(b, image::ImageFormat::Png)
        })?;
        files.push((paths.depth_png, bytes));
    }
    let json = serde_json::to_vec_pretty(set).map_err(|e| CameraError::Write {
        path: dir.join(CAMERAS_FILE),
        detail: e.to_string(),
    })?;
    files.push((dir.join(CAMERAS_FILE), json));
    for (path, bytes) in files {
        crate::atomic_file::atomic_write(&path, &bytes).map_err(|e| CameraError::Write {
            path: path.clone(),
            detail: e.to_string(),
        })?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::super::capture::Capture;
    use super::*;

    #[test]
    fn depth_rounds_to_millimetres() {
        let d = DepthImage::Metres(vec![0.0, 0.0004, 0.0005, 1.2344, 70.0]);
        assert_eq!(depth_millimetres(&d), [0, 0, 1, 1234, 65535]);
    }

    /// A written folder reads back as the same set and frames (depth to the millimetre); a frame
    /// of the wrong size writes nothing.
    #[test]
    fn written_captures_read_back() {
        let mut set = CameraSet::ravens_d415();
        set.cameras.truncate(1);
        set.cameras[0].image_size = [3, 4];
        let frame = Frame {
            color: (0..36).map(|i| i as u8 * 7).collect(),
            depth: DepthImage::Metres((0..12).map(|i| 0.5 + i as f32 * 0.1).collect()),
        };
        let dir = tempfile::tempdir().unwrap();
        let at = dir.path().join("cap");
        write_capture(&at, &set, std::slice::from_ref(&frame)).unwrap();
        let back = Capture::read(&at).unwrap();
        assert_eq!(back.set, set);
        assert_eq!(back.frames[0].color, frame.color);
        assert_eq!(
            back.frames[0].depth,
            DepthImage::Millimetres((0..12).map(|i| 500 + i * 100).collect())
        );
        let short = Frame {
            color: vec![0; 9],
            depth: frame.depth.clone(),
        };
        let none = dir.path().join("none");
        assert!(write_capture(&none, &set, &[short]).is_err());
        assert!(!none.exists());
        let nan = Frame {
            color: frame.color.clone(),
            depth: DepthImage::Metres(vec![f32::NAN; 12]),
        };
        let e = write_capture(&none, &set, &[nan]).unwrap_err().to_string();
        assert!(e.contains("NaN"), "{e}");
        assert!(!none.exists());
    }
}
