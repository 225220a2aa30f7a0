//! The chosen action drawn on a panel: pick (circle), place (circle) and the place rotation
//! (a bar along the placed object's x axis, with a tick on its +x end).

use super::error::VizError;
use plotters::prelude::*;

/// Panel-local drawing of one action, in output pixels.
pub struct ActionMarks {
    /// Centre of the pick cell, if drawn on this panel.
    pub pick: Option<(i32, i32)>,
    /// Centre of the place cell and the place yaw (radians, world frame), if drawn.
    pub place: Option<((i32, i32), f64)>,
    /// Draw a thin line from pick to place.
    pub link: bool,
    /// Marker radius in output pixels.
    pub radius: i32,
}

const PICK: RGBColor = RGBColor(255, 64, 255);
const PLACE: RGBColor = RGBColor(0, 230, 255);

fn err(e: impl std::fmt::Display) -> VizError {
    VizError::Draw {
        what: "action marks",
        detail: e.to_string(),
    }
}

/// Draws `marks` onto an RGB buffer of `size` (width, height).
pub fn draw_marks(buf: &mut [u8], size: (u32, u32), marks: &ActionMarks) -> Result<(), VizError> {
    let root = BitMapBackend::<plotters::backend::RGBPixel>::with_buffer_and_format(buf, size)
        .map_err(err)?
        .into_drawing_area();
    let r = marks.radius;
    let stroke = |c: RGBColor| ShapeStyle {
        color: c.to_rgba(),
        filled: false,
        stroke_width: 2,
    };
    if let (true, Some(p), Some((q, _))) = (marks.link, marks.pick, marks.place) {
        root.draw(&PathElement::new(
            vec![p, q],
            ShapeStyle {
                color: WHITE.mix(0.7),
                filled: false,
                stroke_width: 1,
            },
        ))
        .map_err(err)?;
    }
    if let Some(p) = marks.pick {
        root.draw(&Circle::new(p, r, stroke(PICK))).map_err(err)?;
        root.draw(&Circle::new(p, 2, PICK.filled())).map_err(err)?;
    }
    if let Some(((x, y), yaw)) = marks.place {
        root.draw(&Circle::new((x, y), r, stroke(PLACE)))
            .map_err(err)?;
        // World x runs along image columns and world y along image rows (spec §3.4).
        let len = f64::from(r) * 2.0;
        let (dx, dy) = (yaw.cos() * len, yaw.sin() * len);
        let end = |s: f64| (x + (s * dx).round() as i32, y + (s * dy).round() as i32);
        root.draw(&PathElement::new(vec![end(-1.0), end(1.0)], stroke(PLACE)))
            .map_err(err)?;
        let tip = end(1.0);
        let (nx, ny) = (
            (-dy / len * 4.0).round() as i32,
            (dx / len * 4.0).round() as i32,
        );
        root.draw(&PathElement::new(
            vec![(tip.0 - nx, tip.1 - ny), (tip.0 + nx, tip.1 + ny)],
            stroke(PLACE),
        ))
        .map_err(err)?;
    }
    root.present().map_err(err)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn px(buf: &[u8], w: u32, x: i32, y: i32) -> [u8; 3] {
        let i = 3 * (y as usize * w as usize + x as usize);
        [buf[i], buf[i + 1], buf[i + 2]]
    }

    #[test]
    fn rotation_bar_follows_yaw() {
        let (w, h) = (100u32, 100u32);
        for (yaw, along, across) in [
            (0.0, (70, 50), (50, 70)),
            (std::f64::consts::FRAC_PI_2, (50, 70), (70, 50)),
        ] {
            let mut buf = vec![0u8; (3 * w * h) as usize];
            let marks = ActionMarks {
                pick: None,
                place: Some(((50, 50), yaw)),
                link: false,
                radius: 10,
            };
            draw_marks(&mut buf, (w, h), &marks).unwrap();
            assert_ne!(
                px(&buf, w, along.0, along.1),
                [0, 0, 0],
                "bar at {along:?} for yaw {yaw}"
            );
            assert_eq!(
                px(&buf, w, across.0, across.1),
                [0, 0, 0],
                "nothing at {across:?} for yaw {yaw}"
            );
        }
    }

    #[test]
    fn pick_dot_is_drawn_in_pick_colour() {
        let (w, h) = (40u32, 40u32);
        let mut buf = vec![0u8; (3 * w * h) as usize];
        let marks = ActionMarks {
            pick: Some((20, 20)),
            place: None,
            link: true,
            radius: 6,
        };
        draw_marks(&mut buf, (w, h), &marks).unwrap();
        assert_eq!(px(&buf, w, 20, 20), [255, 64, 255]);
        assert_eq!(px(&buf, w, 2, 2), [0, 0, 0]);
    }
}
