//! Pictures of an observation for people: the colour map, the height map as a colour ramp,
//! and an oblique shaded view built from the two maps. PNG files are written atomically.

use crate::atomic_file::atomic_write;
use crate::vocab::{Observation, OBS_H, OBS_W};
use image::{ImageFormat, Rgb, RgbImage};
use std::path::Path;

/// Why a picture could not be written.
#[derive(Debug, thiserror::Error)]
pub enum PictureError {
    #[error(
        "cannot write picture {path}: {source} (check that the folder exists and is writable)"
    )]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("cannot encode picture {path}: {source}")]
    Encode {
        path: String,
        source: image::ImageError,
    },
}

/// Image orientation: the maps are stored with rows ↔ world y and columns ↔ world x; pictures
/// show them as stored (row 0 = y = −0.5 at the top, column 0 = x = 0.25 at the left).
pub fn color_image(obs: &Observation) -> RgbImage {
    RgbImage::from_fn(OBS_W as u32, OBS_H as u32, |c, r| {
        Rgb(obs.rgb(r as usize, c as usize))
    })
}

/// A perceptual ramp (dark blue → green → yellow) for t in [0, 1].
pub fn ramp(t: f32) -> [u8; 3] {
    const STOPS: [[f32; 3]; 5] = [
        [0.07, 0.04, 0.30],
        [0.15, 0.35, 0.60],
        [0.13, 0.62, 0.52],
        [0.55, 0.80, 0.25],
        [0.99, 0.91, 0.15],
    ];
    let t = t.clamp(0.0, 1.0) * (STOPS.len() - 1) as f32;
    let i = (t.floor() as usize).min(STOPS.len() - 2);
    let f = t - i as f32;
    let mix = |k: usize| ((STOPS[i][k] * (1.0 - f) + STOPS[i + 1][k] * f) * 255.0).round() as u8;
    [mix(0), mix(1), mix(2)]
}

/// The height map through [`ramp`], 0 m → dark, `max_height` (or the map's maximum when
/// `None`, at least 1 cm) → yellow.
pub fn height_image(obs: &Observation, max_height: Option<f32>) -> RgbImage {
    let top = max_height
        .unwrap_or_else(|| obs.height.iter().copied().fold(0.0f32, f32::max))
        .max(0.01);
    RgbImage::from_fn(OBS_W as u32, OBS_H as u32, |c, r| {
        Rgb(ramp(obs.height_at(r as usize, c as usize) / top))
    })
}

/// Pixels per map cell in the oblique view.
const OBLIQUE_SCALE: usize = 3;
/// Screen pixels per metre of height in the oblique view.
const OBLIQUE_LIFT: f32 = 700.0;
/// Screen rows per map column (foreshortening of the table in the oblique view).
const OBLIQUE_DEPTH: f32 = 0.7;

/// An oblique view of the maps as seen from beyond x = 0.75 looking back and down: each cell
/// is drawn as a column of its height (top in its colour, front faces darker), far cells first.
/// Screen columns follow world y, screen rows world x (far at the top) lifted by height.
pub fn oblique_image(obs: &Observation) -> RgbImage {
    let s = OBLIQUE_SCALE;
    let depth = (OBS_W * s) as f32 * OBLIQUE_DEPTH;
    let top_height = obs.height.iter().copied().fold(0.0f32, f32::max);
    let max_lift = (top_height * OBLIQUE_LIFT).ceil() as usize + 4;
    let (w, h) = (OBS_H * s, depth as usize + max_lift + s);
    let mut img = RgbImage::from_pixel(w as u32, h as u32, Rgb([239, 239, 239]));
    // Far (x = 0.25, column 0) to near (column 159).
    for col in 0..OBS_W {
        let base = max_lift as f32 + col as f32 * s as f32 * OBLIQUE_DEPTH;
        for row in 0..OBS_H {
            let rgb = obs.rgb(row, col);
            let lift = obs.height_at(row, col) * OBLIQUE_LIFT;
            let top = (base - lift).max(0.0) as usize;
            let bottom = (base + s as f32 * OBLIQUE_DEPTH).ceil() as usize;
            let side = rgb.map(|c| (c as f32 * 0.6) as u8);
            for y in top..bottom.min(h) {
                let color = if y < top + s.max(2) { rgb } else { side };
                for x in row * s..(row + 1) * s {
                    img.put_pixel(x as u32, y as u32, Rgb(color));
                }
            }
        }
    }
    img
}

/// Writes `img` as a PNG at `path` (atomically: [`atomic_write`]).
pub fn save_png(img: &RgbImage, path: &Path) -> Result<(), PictureError> {
    let name = path.display().to_string();
    let mut buf = std::io::Cursor::new(Vec::new());
    img.write_to(&mut buf, ImageFormat::Png)
        .map_err(|source| PictureError::Encode {
            path: name.clone(),
            source,
        })?;
    atomic_write(path, buf.get_ref()).map_err(|source| PictureError::Io { path: name, source })
}

/// Writes the colour map, the height ramp and the oblique view as `<stem>.color.png`,
/// `<stem>.height.png` and `<stem>.oblique.png` next to each other; returns the three paths.
pub fn save_observation_pictures(
    obs: &Observation,
    dir: &Path,
    stem: &str,
) -> Result<[std::path::PathBuf; 3], PictureError> {
    let paths = ["color", "height", "oblique"].map(|k| dir.join(format!("{stem}.{k}.png")));
    save_png(&color_image(obs), &paths[0])?;
    save_png(&height_image(obs, None), &paths[1])?;
    save_png(&oblique_image(obs), &paths[2])?;
    Ok(paths)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scene() -> Observation {
        let mut obs = Observation::empty();
        for r in 100..140 {
            for c in 40..60 {
                let i = r * OBS_W + c;
                obs.height[i] = 0.05;
                obs.color[3 * i..3 * i + 3].copy_from_slice(&[239, 81, 83]);
            }
        }
        obs
    }

    #[test]
    fn pictures_show_the_maps() {
        let obs = scene();
        let c = color_image(&obs);
        assert_eq!(c.dimensions(), (OBS_W as u32, OBS_H as u32));
        assert_eq!(c.get_pixel(50, 120).0, [239, 81, 83]);
        let h = height_image(&obs, None);
        assert_eq!(h.get_pixel(50, 120).0, ramp(1.0));
        assert_eq!(h.get_pixel(0, 0).0, ramp(0.0));
        let o = oblique_image(&obs);
        // Somewhere in the oblique view the block's top colour shows.
        assert!(o.pixels().any(|p| p.0 == [239, 81, 83]));
    }

    #[test]
    fn save_is_atomic_and_reports_bad_folders() {
        let dir = tempfile::tempdir().expect("temp dir");
        let paths = save_observation_pictures(&scene(), dir.path(), "obs").expect("written");
        for p in &paths {
            let img = image::open(p).expect("readable png");
            assert!(img.width() > 0);
        }
        let names: Vec<_> = std::fs::read_dir(dir.path()).unwrap().flatten().collect();
        assert_eq!(names.len(), 3, "no temporary files left behind");
        // A path below a regular file cannot be created.
        let err = save_png(&color_image(&scene()), &paths[0].join("obs.png"));
        assert!(matches!(err, Err(PictureError::Io { .. })));
    }
}
