//! Pictures of one episode as it runs: a PNG per step and, at the end, an animated GIF.
//! `cliport eval --save-dir` and `cliport run --save-dir` call [`EpisodeRecorder::on_step`]
//! from the episode loop's per-step callback.

use super::error::VizError;
use super::gif::write_gif;
use super::step::{step_picture, write_png, StepCaption};
use crate::agent::Affordances;
use crate::vocab::Action;
use crate::vocab::Observation;
use image::RgbImage;
use std::path::{Path, PathBuf};

/// How long each GIF frame shows.
const FRAME_MS: u32 = 800;

/// Collects the pictures of one episode in its own folder.
pub struct EpisodeRecorder {
    dir: PathBuf,
    frames: Vec<RgbImage>,
    error: Option<VizError>,
}

impl EpisodeRecorder {
    /// Pictures go to `dir` (created on the first picture).
    pub fn new(dir: &Path) -> Self {
        Self {
            dir: dir.to_path_buf(),
            frames: Vec::new(),
            error: None,
        }
    }

    /// The episode's folder.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Draws step `index` (the observation acted on, the instruction given, the action taken,
    /// the agent's maps if any, the cumulative reward after it) and saves `step-NNN.png`.
    /// Errors are kept and reported by [`Self::finish`], so the episode itself runs on.
    pub fn on_step(
        &mut self,
        index: usize,
        obs: &Observation,
        instruction: &str,
        action: &Action,
        affordances: Option<&Affordances>,
        reward: f64,
    ) {
        if self.error.is_some() {
            return;
        }
        let caption = StepCaption {
            instruction,
            step: index,
            reward,
        };
        let result = step_picture(obs, Some(action), affordances, Some(&caption)).and_then(|img| {
            write_png(&self.dir.join(format!("step-{index:03}.png")), &img)?;
            Ok(img)
        });
        match result {
            Ok(img) => self.frames.push(img),
            Err(e) => self.error = Some(e),
        }
    }

    /// Adds the scene after the last action (`final.png`, and the GIF's last frame, padded to
    /// the size of the step frames). `steps` and `reward` are the episode's totals.
    pub fn on_final(&mut self, obs: &Observation, instruction: &str, steps: usize, reward: f64) {
        if self.error.is_some() {
            return;
        }
        let caption = StepCaption {
            instruction,
            step: steps,
            reward,
        };
        let result = step_picture(obs, None, None, Some(&caption)).and_then(|img| {
            write_png(&self.dir.join("final.png"), &img)?;
            Ok(img)
        });
        match result {
            Ok(img) => {
                let frame = match self.frames.first() {
                    Some(f) if f.dimensions() != img.dimensions() => {
                        let mut padded =
                            RgbImage::from_pixel(f.width(), f.height(), image::Rgb([28, 28, 32]));
                        image::imageops::replace(&mut padded, &img, 0, 0);
                        padded
                    }
                    _ => img,
                };
                self.frames.push(frame);
            }
            Err(e) => self.error = Some(e),
        }
    }

    /// Writes `episode.gif` (when there was at least one step) and returns the first error.
    pub fn finish(self) -> Result<Option<PathBuf>, VizError> {
        if let Some(e) = self.error {
            return Err(e);
        }
        if self.frames.is_empty() {
            return Ok(None);
        }
        let path = self.dir.join("episode.gif");
        write_gif(&path, &self.frames, FRAME_MS)?;
        Ok(Some(path))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vocab::Pixel;
    use crate::vocab::Pose;

    #[test]
    fn writes_a_png_per_step_and_a_gif() {
        let dir = tempfile::tempdir().unwrap();
        let ep = dir.path().join("ep");
        let mut rec = EpisodeRecorder::new(&ep);
        let action = Action {
            pick: Pose::from_yaw([0.5, 0.0, 0.0], 0.0),
            place: Pose::from_yaw([0.6, 0.0, 0.0], 1.0),
            pick_px: Pixel::new(100, 50),
            place_px: Pixel::new(200, 90),
            rot: crate::vocab::Rotations::EXPERT.index(0),
            pick_confidence: 1.0,
            place_confidence: 1.0,
        };
        let obs = Observation::empty();
        rec.on_step(0, &obs, "pack the red blocks", &action, None, 0.5);
        rec.on_step(1, &obs, "pack the red blocks", &action, None, 1.0);
        rec.on_final(&obs, "pack the red blocks", 2, 1.0);
        let gif = rec.finish().unwrap().unwrap();
        assert!(ep.join("step-000.png").is_file() && ep.join("step-001.png").is_file());
        assert!(ep.join("final.png").is_file());
        assert!(std::fs::read(gif).unwrap().starts_with(b"GIF89a"));
    }

    #[test]
    fn no_steps_no_gif() {
        let dir = tempfile::tempdir().unwrap();
        assert!(EpisodeRecorder::new(dir.path()).finish().unwrap().is_none());
    }
}
