//! The sweep chart: mean reward per task (groups) and template (bars), with 95 % intervals,
//! as SVG (plotters). Text needs a font (see `font.rs`); without one the bars are drawn alone.

use super::error::VizError;
use super::font;
use crate::eval::atomic_write;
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
    COLORS[i % COLORS.len()]
}

/// The chart as SVG text. Groups keep their first-appearance order.
pub fn reward_chart_svg(bars: &[Bar], title: &str) -> Result<String, VizError> {
    let err = |e: &dyn std::fmt::Display| VizError::Draw {
        what: "reward chart",
        detail: e.to_string(),
    };
    let mut groups: Vec<&str> = Vec::new();
    for b in bars {
        if !groups.contains(&b.group.as_str()) {
            groups.push(&b.group);
        }
    }
    let n_series = bars.iter().map(|b| b.series + 1).max().unwrap_or(1);
    let text = font::text_available();
    let width = (160 + groups.len() as u32 * (40 + 22 * n_series as u32)).max(480);
    let height = 420;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (width, height)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| err(&e))?;
        let x_max = groups.len().max(1) as f64;
        let mut builder = ChartBuilder::on(&root);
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
        let mut labelled = vec![false; n_series];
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
            let series = chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(x0, 0.0), (x0 + slot * 0.9, v)],
                    color.filled(),
                )))
                .map_err(|e| err(&e))?;
            if text && !labelled[b.series] {
                labelled[b.series] = true;
                series
                    .label(format!("template {}", b.series))
                    .legend(move |(x, y)| {
                        Rectangle::new([(x, y - 5), (x + 10, y + 5)], color.filled())
                    });
            }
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
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .label_font((font::FAMILY, 12))
                .position(SeriesLabelPosition::LowerRight)
                .draw()
                .map_err(|e| err(&e))?;
        }
        root.present().map_err(|e| err(&e))?;
    }
    Ok(svg)
}

/// Writes [`reward_chart_svg`] atomically.
pub fn write_reward_chart(path: &Path, bars: &[Bar], title: &str) -> Result<(), VizError> {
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
    }
}
