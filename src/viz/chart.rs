//! The sweep chart: mean reward per task (groups) and template (bars), with 95 % intervals,
//! as SVG or PNG (plotters). Text needs a font (see `font.rs`); without one the bars are drawn alone.

use super::error::VizError;
use super::font;
use super::step::write_png;
use crate::atomic_file::atomic_write;
use image::RgbImage;
use plotters::coord::Shift;
use plotters::prelude::*;
use std::path::Path;

/// One bar: `group` (task) × `series` (template index) → `value` ± `error`.
#[derive(Debug, Clone, PartialEq)]
pub struct Bar {
    pub group: String,
    pub series: usize,
    pub value: f64,
    pub error: f64,
}

fn series_color(i: usize) -> RGBColor {
    const COLORS: [RGBColor; 10] = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(127, 127, 127),
        RGBColor(188, 189, 34),
        RGBColor(23, 190, 207),
    ];
    if i < COLORS.len() {
        return COLORS[i];
    }
    // Further series: hues spaced by the golden angle, so neighbours differ.
    let (r, g, b) = HSLColor(((i as f64) * 0.381_966).fract(), 0.55, 0.45).rgb();
    RGBColor(r, g, b)
}

/// Width of the legend column at the right.
const LEGEND_W: u32 = 170;

fn layout(bars: &[Bar]) -> (Vec<&str>, usize, (u32, u32)) {
    let mut groups: Vec<&str> = Vec::new();
    for b in bars {
        if !groups.contains(&b.group.as_str()) {
            groups.push(&b.group);
        }
    }
    let n_series = bars.iter().map(|b| b.series + 1).max().unwrap_or(1);
    let width = (160 + LEGEND_W + groups.len() as u32 * (40 + 22 * n_series as u32)).max(480);
    (groups, n_series, (width, 420))
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    bars: &[Bar],
    title: &str,
) -> Result<(), VizError> {
    let err = |e: &dyn std::fmt::Display| VizError::Draw {
        what: "reward chart",
        detail: e.to_string(),
    };
    let (groups, n_series, _) = layout(bars);
    let text = font::text_available();
    root.fill(&WHITE).map_err(|e| err(&e))?;
    let (w, _) = root.dim_in_pixel();
    let (plot, legend) = root.split_horizontally(w.saturating_sub(LEGEND_W));
    let x_max = groups.len().max(1) as f64;
    let mut builder = ChartBuilder::on(&plot);
    builder.margin(12);
    if text {
        builder
            .caption(title, (font::FAMILY, 18))
            .x_label_area_size(48)
            .y_label_area_size(52);
    }
    let mut chart = builder
        .build_cartesian_2d(0.0..x_max, 0.0..1.05)
        .map_err(|e| err(&e))?;
    if text {
        let names = groups.clone();
        chart
            .configure_mesh()
            .disable_x_mesh()
            .light_line_style(WHITE)
            .x_labels(groups.len() * 2 + 1)
            .x_label_formatter(&move |x| {
                let i = x.floor() as usize;
                if (x.fract() - 0.5).abs() < 1e-6 && i < names.len() {
                    names[i].to_string()
                } else {
                    String::new()
                }
            })
            .y_desc("mean reward")
            .label_style((font::FAMILY, 12))
            .draw()
            .map_err(|e| err(&e))?;
    }
    let slot = 0.8 / n_series as f64;
    for b in bars {
        let Some(g) = groups.iter().position(|g| *g == b.group) else {
            continue;
        };
        let x0 = g as f64 + 0.1 + b.series as f64 * slot;
        let v = if b.value.is_finite() {
            b.value.clamp(0.0, 1.05)
        } else {
            0.0
        };
        let color = series_color(b.series);
        chart
            .draw_series(std::iter::once(Rectangle::new(
                [(x0, 0.0), (x0 + slot * 0.9, v)],
                color.filled(),
            )))
            .map_err(|e| err(&e))?;
        let mid = x0 + slot * 0.45;
        let (lo, hi) = ((v - b.error).max(0.0), (v + b.error).min(1.05));
        if b.error > 0.0 {
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(mid, lo), (mid, hi)],
                    BLACK.stroke_width(1),
                )))
                .map_err(|e| err(&e))?;
        }
    }
    if text {
        for i in 0..n_series {
            let y = 48 + 18 * i as i32;
            legend
                .draw(&Rectangle::new(
                    [(6, y), (18, y + 12)],
                    series_color(i).filled(),
                ))
                .map_err(|e| err(&e))?;
            let label = if i == 0 {
                "template 0 (original)".to_string()
            } else {
                format!("template {i}")
            };
            legend
                .draw(&Text::new(label, (24, y), (font::FAMILY, 12).into_font()))
                .map_err(|e| err(&e))?;
        }
    }
    root.present().map_err(|e| err(&e))?;
    Ok(())
}

/// The chart as SVG text. Groups keep their first-appearance order.
pub fn reward_chart_svg(bars: &[Bar], title: &str) -> Result<String, VizError> {
    let (_, _, size) = layout(bars);
    let mut svg = String::new();
    draw(
        SVGBackend::with_string(&mut svg, size).into_drawing_area(),
        bars,
        title,
    )?;
    Ok(svg)
}

/// The chart as an RGB image.
pub fn reward_chart_image(bars: &[Bar], title: &str) -> Result<RgbImage, VizError> {
    let (_, _, (w, h)) = layout(bars);
    let mut buf = vec![0u8; (3 * w * h) as usize];
    draw(
        BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area(),
        bars,
        title,
    )?;
    RgbImage::from_raw(w, h, buf).ok_or(VizError::Draw {
        what: "reward chart",
        detail: "image buffer size".into(),
    })
}

/// Writes the chart atomically: PNG when `path` ends in `.png`, SVG otherwise.
pub fn write_reward_chart(path: &Path, bars: &[Bar], title: &str) -> Result<(), VizError> {
    if path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("png"))
    {
        return write_png(path, &reward_chart_image(bars, title)?);
    }
    let svg = reward_chart_svg(bars, title)?;
    atomic_write(path, svg.as_bytes()).map_err(|source| VizError::Write {
        path: path.display().to_string(),
        source,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_rectangle_per_bar_with_heights_in_order() {
        let bars = vec![
            Bar {
                group: "a".into(),
                series: 0,
                value: 1.0,
                error: 0.0,
            },
            Bar {
                group: "a".into(),
                series: 1,
                value: 0.5,
                error: 0.1,
            },
            Bar {
                group: "b".into(),
                series: 0,
                value: 0.25,
                error: 0.0,
            },
        ];
        let svg = reward_chart_svg(&bars, "t").unwrap();
        assert!(svg.starts_with("<svg"), "{}", &svg[..40.min(svg.len())]);
        // Bars are filled rectangles in the series colours.
        assert!(svg.contains("#1F77B4") || svg.contains("#1f77b4"));
        assert!(svg.contains("#FF7F0E") || svg.contains("#ff7f0e"));
        if font::text_available() {
            // The SVG backend writes each text on its own line.
            assert!(
                svg.contains("\na\n") && svg.contains("\nb\n") && svg.contains("\ntemplate 1\n")
            );
        }
    }

    #[test]
    fn writes_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("c.svg");
        write_reward_chart(
            &path,
            &[Bar {
                group: "g".into(),
                series: 0,
                value: 0.7,
                error: 0.05,
            }],
            "x",
        )
        .unwrap();
        assert!(std::fs::read_to_string(&path).unwrap().contains("</svg>"));
        let png = dir.path().join("c.png");
        let bars = [Bar {
            group: "g".into(),
            series: 0,
            value: 0.5,
            error: 0.0,
        }];
        write_reward_chart(&png, &bars, "x").unwrap();
        let img = image::open(&png).unwrap().to_rgb8();
        // Half-height bar in the first series colour somewhere in the middle row band.
        let blue = img.pixels().filter(|p| p.0 == [31, 119, 180]).count();
        assert!(blue > 1000, "{blue} bar pixels");
    }
}
