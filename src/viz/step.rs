//! The picture of one step: the colour map with the chosen pick and place marked and the
//! place rotation drawn; with a learned agent, two more panels with the pick heatmap and the
//! best-rotation place heatmap laid over the colour map. A caption line names the
//! instruction, step and reward when a font is available.

use super::error::VizError;
use super::font;
use super::heatmap::overlay_heatmap;
use super::marks::{draw_marks, ActionMarks};
use crate::agent::Affordances;
use crate::atomic_file::atomic_write;
use crate::vocab::Action;
use crate::vocab::{Observation, Pixel, OBS_H, OBS_W};
use image::RgbImage;
use plotters::prelude::*;
use std::path::Path;

/// Output pixels per heightmap cell.
pub const PANEL_SCALE: u32 = 2;
const GAP: u32 = 6;
const CAPTION_H: u32 = 58;
/// Instruction lines shown in the caption before it is cut with an ellipsis.
const CAPTION_LINES: usize = 2;
const BACKGROUND: [u8; 3] = [28, 28, 32];

/// Text under which a step is shown.
#[derive(Debug, Clone, Copy)]
pub struct StepCaption<'a> {
    pub instruction: &'a str,
    pub step: usize,
    /// Cumulative reward after the step.
    pub reward: f64,
}

fn centre(off_x: u32, off_y: u32, p: Pixel) -> (i32, i32) {
    let s = PANEL_SCALE;
    (
        (off_x + p.col as u32 * s + s / 2) as i32,
        (off_y + p.row as u32 * s + s / 2) as i32,
    )
}

fn blit(canvas: &mut RgbImage, panel: &[u8], off_x: u32, off_y: u32) {
    for row in 0..OBS_H as u32 {
        for col in 0..OBS_W as u32 {
            let i = 3 * (row as usize * OBS_W + col as usize);
            let px = image::Rgb([panel[i], panel[i + 1], panel[i + 2]]);
            for dy in 0..PANEL_SCALE {
                for dx in 0..PANEL_SCALE {
                    canvas.put_pixel(
                        off_x + col * PANEL_SCALE + dx,
                        off_y + row * PANEL_SCALE + dy,
                        px,
                    );
                }
            }
        }
    }
}

/// Word-wraps `text` into at most `max_lines` lines of at most `width` characters; what does
/// not fit ends in an ellipsis.
fn wrap(text: &str, width: usize, max_lines: usize) -> Vec<String> {
    let mut lines: Vec<String> = Vec::new();
    let mut current = String::new();
    for word in text.split_whitespace() {
        let candidate = if current.is_empty() {
            word.to_string()
        } else {
            format!("{current} {word}")
        };
        if candidate.chars().count() <= width || current.is_empty() {
            current = candidate;
        } else {
            lines.push(std::mem::replace(&mut current, word.to_string()));
        }
    }
    if !current.is_empty() {
        lines.push(current);
    }
    let cut = lines.len() > max_lines;
    lines.truncate(max_lines);
    for line in lines.iter_mut() {
        if line.chars().count() > width {
            *line = line.chars().take(width.saturating_sub(1)).collect();
            line.push('…');
        }
    }
    if cut {
        if let Some(last) = lines.last_mut() {
            let keep = width.saturating_sub(1).min(last.chars().count());
            *last = last.chars().take(keep).collect::<String>() + "…";
        }
    }
    lines
}

fn draw_caption(
    canvas: &mut RgbImage,
    caption: &StepCaption,
    acting: bool,
    panel_labels: &[(i32, String)],
) -> Result<(), VizError> {
    let err = |e: &dyn std::fmt::Display| VizError::Draw {
        what: "caption",
        detail: e.to_string(),
    };
    let (w, h) = canvas.dimensions();
    let max_chars = (w / 8).max(8) as usize;
    let lines = wrap(caption.instruction, max_chars, CAPTION_LINES);
    let root = BitMapBackend::with_buffer(canvas.as_mut(), (w, h)).into_drawing_area();
    let style = (font::FAMILY, 15).into_font().color(&WHITE);
    for (i, line) in lines.into_iter().enumerate() {
        root.draw(&Text::new(line, (6, 4 + 18 * i as i32), style.clone()))
            .map_err(|e| err(&e))?;
    }
    let info = if acting {
        format!(
            "step {} · reward after it {:.3}",
            caption.step, caption.reward
        )
    } else {
        format!(
            "after {} steps · reward {:.3}",
            caption.step, caption.reward
        )
    };
    let style2 = (font::FAMILY, 13)
        .into_font()
        .color(&RGBColor(180, 180, 190));
    let y = 4 + 18 * CAPTION_LINES as i32;
    root.draw(&Text::new(info, (6, y), style2.clone()))
        .map_err(|e| err(&e))?;
    for (x, label) in panel_labels {
        root.draw(&Text::new(label.as_str(), (*x + 6, y), style2.clone()))
            .map_err(|e| err(&e))?;
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

/// Draws one step. `action` is the action taken from `obs` (none for a final frame);
/// `affordances` adds the heatmap panels (a map of the wrong size is left out).
pub fn step_picture(
    obs: &Observation,
    action: Option<&Action>,
    affordances: Option<&Affordances>,
    caption: Option<&StepCaption>,
) -> Result<RgbImage, VizError> {
    let cells = OBS_H * OBS_W;
    if obs.color.len() != cells * 3 {
        return Err(VizError::Draw {
            what: "step",
            detail: format!(
                "colour map has {} values, expected {}",
                obs.color.len(),
                cells * 3
            ),
        });
    }
    let aff = affordances.filter(|a| a.pick.len() == cells && a.place.len() == cells);
    let panels = if aff.is_some() { 3 } else { 1 };
    let pw = OBS_W as u32 * PANEL_SCALE;
    let ph = OBS_H as u32 * PANEL_SCALE;
    let top = if caption.is_some() && font::text_available() {
        CAPTION_H
    } else {
        0
    };
    let width = panels * pw + (panels - 1) * GAP;
    let mut canvas = RgbImage::from_pixel(width, top + ph, image::Rgb(BACKGROUND));

    blit(&mut canvas, &obs.color, 0, top);
    if let Some(a) = aff {
        let mut pick = obs.color.clone();
        overlay_heatmap(&mut pick, &a.pick);
        blit(&mut canvas, &pick, pw + GAP, top);
        let mut place = obs.color.clone();
        overlay_heatmap(&mut place, &a.place);
        blit(&mut canvas, &place, 2 * (pw + GAP), top);
    }
    if let Some(act) = action {
        let yaw = act.place.yaw();
        let size = canvas.dimensions();
        let radius = 5 * PANEL_SCALE as i32;
        let all = ActionMarks {
            pick: Some(centre(0, top, act.pick_px)),
            place: Some((centre(0, top, act.place_px), yaw)),
            link: true,
            radius,
        };
        draw_marks(canvas.as_mut(), size, &all)?;
        if aff.is_some() {
            let pick_only = ActionMarks {
                pick: Some(centre(pw + GAP, top, act.pick_px)),
                place: None,
                link: false,
                radius,
            };
            draw_marks(canvas.as_mut(), size, &pick_only)?;
            let place_only = ActionMarks {
                pick: None,
                place: Some((centre(2 * (pw + GAP), top, act.place_px), yaw)),
                link: false,
                radius,
            };
            draw_marks(canvas.as_mut(), size, &place_only)?;
        }
    }
    if let (Some(c), true) = (caption, top > 0) {
        let labels = match aff {
            Some(a) => vec![
                ((pw + GAP) as i32, "pick heatmap".to_string()),
                (
                    (2 * (pw + GAP)) as i32,
                    format!("place heatmap, rotation {}", a.place_rot),
                ),
            ],
            None => Vec::new(),
        };
        draw_caption(&mut canvas, c, action.is_some(), &labels)?;
    }
    Ok(canvas)
}

/// Encodes `img` as PNG and writes it atomically.
pub fn write_png(path: &Path, img: &RgbImage) -> Result<(), VizError> {
    let mut bytes = Vec::new();
    img.write_to(
        &mut std::io::Cursor::new(&mut bytes),
        image::ImageFormat::Png,
    )
    .map_err(|e| VizError::Encode {
        what: "PNG",
        detail: e.to_string(),
    })?;
    atomic_write(path, &bytes).map_err(|source| VizError::Write {
        path: path.display().to_string(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vocab::Pose;

    fn action() -> Action {
        Action {
            pick: Pose::from_yaw([0.5, 0.0, 0.02], 0.0),
            place: Pose::from_yaw([0.6, 0.1, 0.02], 0.3),
            pick_px: Pixel::new(160, 80),
            place_px: Pixel::new(192, 112),
            rot: crate::vocab::Rotations::EXPERT.index(1),
            pick_confidence: 1.0,
            place_confidence: 1.0,
        }
    }

    #[test]
    fn oracle_step_is_one_panel_with_marks() {
        let obs = Observation::empty();
        let img = step_picture(&obs, Some(&action()), None, None).unwrap();
        assert_eq!(
            img.dimensions(),
            (OBS_W as u32 * PANEL_SCALE, OBS_H as u32 * PANEL_SCALE)
        );
        let (x, y) = centre(0, 0, Pixel::new(160, 80));
        assert_eq!(
            img.get_pixel(x as u32, y as u32).0,
            [255, 64, 255],
            "pick dot"
        );
        assert_eq!(img.get_pixel(2, 2).0, [0, 0, 0], "empty cells stay black");
    }

    #[test]
    fn heatmaps_add_two_panels_peaking_where_the_map_peaks() {
        let obs = Observation::empty();
        let cells = OBS_H * OBS_W;
        let mut pick = vec![0.0f32; cells];
        pick[10 * OBS_W + 20] = 1.0;
        let aff = Affordances {
            pick,
            place: vec![0.5; cells],
            place_rot: 0,
        };
        let img = step_picture(&obs, None, Some(&aff), None).unwrap();
        let pw = OBS_W as u32 * PANEL_SCALE;
        assert_eq!(img.width(), 3 * pw + 2 * GAP);
        let (x, y) = centre(pw + GAP, 0, Pixel::new(10, 20));
        let peak = img.get_pixel(x as u32, y as u32).0;
        let off = img.get_pixel(x as u32 + 20, y as u32).0;
        assert!(
            peak.iter().map(|&v| v as u32).sum::<u32>() > 500,
            "{peak:?}"
        );
        assert!(off.iter().map(|&v| v as u32).sum::<u32>() < 100, "{off:?}");
        // A constant place map is its own maximum everywhere: the whole panel is bright.
        let p = img.get_pixel(2 * (pw + GAP) + 5, 5).0;
        assert!(p.iter().map(|&v| v as u32).sum::<u32>() > 500, "{p:?}");
    }

    #[test]
    fn wrong_sized_maps_are_left_out_and_bad_observation_is_an_error() {
        let obs = Observation::empty();
        let aff = Affordances {
            pick: vec![0.0; 3],
            place: vec![0.0; 3],
            place_rot: 0,
        };
        assert_eq!(
            step_picture(&obs, None, Some(&aff), None).unwrap().width(),
            OBS_W as u32 * PANEL_SCALE
        );
        let bad = Observation {
            color: vec![0; 5],
            height: vec![],
        };
        assert!(step_picture(&bad, None, None, None).is_err());
    }

    #[test]
    fn captions_wrap_on_words_and_cut_with_an_ellipsis() {
        assert_eq!(
            wrap("pack all the red blocks", 12, 2),
            ["pack all the", "red blocks"]
        );
        assert_eq!(wrap("a b c d e f", 3, 2), ["a b", "c …"]);
        assert_eq!(wrap("abcdefghij", 4, 2), ["abc…"]);
        assert!(wrap("", 10, 2).is_empty());
    }

    #[test]
    fn png_round_trips() {
        let dir = tempfile::tempdir().unwrap();
        let img = step_picture(&Observation::empty(), Some(&action()), None, None).unwrap();
        let path = dir.path().join("s.png");
        write_png(&path, &img).unwrap();
        let back = image::open(&path).unwrap().to_rgb8();
        assert_eq!(back, img);
    }
}
