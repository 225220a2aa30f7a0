//! Kitting-piece outlines (spec `tasks.md` Appendix B): object frame, millimetres, after the
//! original's 0.003 in-plane mesh scale. Pieces are these outlines extruded from z = 0 to 20 mm.

use std::f64::consts::{FRAC_PI_2, PI, TAU};

/// One closed loop of an outline.
#[derive(Debug, Clone, Copy)]
pub enum Loop {
    /// Vertices in millimetres.
    Points(&'static [[f64; 2]]),
    /// A regular polygon approximating a circle centred at the origin.
    Circle { radius: f64, segments: usize },
}

impl Loop {
    /// The vertices in millimetres.
    pub fn vertices(&self) -> Vec<[f64; 2]> {
        match *self {
            Loop::Points(p) => p.to_vec(),
            Loop::Circle { radius, segments } => (0..segments)
                .map(|i| {
                    let a = TAU * i as f64 / segments as f64;
                    [radius * a.cos(), radius * a.sin()]
                })
                .collect(),
        }
    }
}

/// A kitting shape: name (as used in instructions), its outline and its yaw symmetry.
#[derive(Debug, Clone, Copy)]
pub struct KitOutline {
    pub name: &'static str,
    /// Top-face area the spec reports (mm²), for checking the outline.
    pub area_mm2: f64,
    /// Yaw symmetry S of the pose metric (2π = none, 0 = any yaw).
    pub symmetry: f64,
    pub outer: Loop,
    pub hole: Option<Loop>,
}

/// Number of kitting shapes.
pub const KIT_SHAPE_COUNT: usize = 20;

/// The outline of shape `index` (0..20), or `None` if out of range.
pub fn kit_outline(index: usize) -> Option<&'static KitOutline> {
    KIT_OUTLINES.get(index)
}

/// The outlines in shape-index order (spec §9 names).
pub static KIT_OUTLINES: [KitOutline; KIT_SHAPE_COUNT] = [
    // 00
    KitOutline {
        name: "letter R shape",
        area_mm2: 1538.0,
        symmetry: TAU,
        outer: Loop::Points(&[
            [-20.3, -28.4],
            [-20.3, 28.4],
            [-4.4, 28.4],
            [6.0, 26.7],
            [10.3, 24.3],
            [13.4, 20.7],
            [15.2, 16.4],
            [15.8, 11.6],
            [15.4, 6.7],
            [13.8, 2.7],
            [10.5, -1.4],
            [6.6, -4.0],
            [20.3, -27.6],
            [7.8, -28.4],
            [-4.5, -7.2],
            [-8.4, -7.1],
            [-8.5, -28.4],
        ]),
        hole: Some(Loop::Points(&[
            [-8.4, 3.7],
            [-1.9, 3.9],
            [1.2, 5.0],
            [2.5, 6.3],
            [3.6, 9.3],
            [3.6, 12.3],
            [1.7, 16.0],
            [-2.0, 17.4],
            [-8.5, 17.5],
        ])),
    },
    // 01
    KitOutline {
        name: "letter A shape",
        area_mm2: 1317.0,
        symmetry: TAU,
        outer: Loop::Points(&[
            [-24.9, -28.0],
            [-4.8, 28.5],
            [4.8, 28.5],
            [24.9, -28.0],
            [13.4, -28.5],
            [7.6, -12.5],
            [-7.7, -12.5],
            [-13.5, -28.5],
        ]),
        hole: Some(Loop::Points(&[[-4.4, -2.0], [4.5, -1.9], [0.1, 9.0]])),
    },
    // 02
    KitOutline {
        name: "triangle",
        area_mm2: 1809.0,
        symmetry: TAU / 3.0,
        outer: Loop::Points(&[[0.0, -30.0], [-30.0, 30.0], [30.0, 30.0]]),
        hole: None,
    },
    // 03
    KitOutline {
        name: "square",
        area_mm2: 3612.0,
        symmetry: FRAC_PI_2,
        outer: Loop::Points(&[[-30.0, -30.0], [-30.0, 30.0], [30.0, 30.0], [30.0, -30.0]]),
        hole: None,
    },
    // 04
    KitOutline {
        name: "plus",
        area_mm2: 2712.0,
        symmetry: FRAC_PI_2,
        outer: Loop::Points(&[
            [-15.0, -30.0],
            [-15.0, -15.1],
            [-30.0, -15.0],
            [-30.0, 15.0],
            [-15.1, 15.0],
            [-15.0, 30.0],
            [15.0, 30.0],
            [15.0, 15.1],
            [30.0, 15.0],
            [30.0, -15.0],
            [15.1, -15.0],
            [15.0, -30.0],
        ]),
        hole: None,
    },
    // 05
    KitOutline {
        name: "letter T shape",
        area_mm2: 1848.0,
        symmetry: TAU,
        outer: Loop::Points(&[
            [-30.0, -9.0],
            [-30.0, 9.0],
            [11.9, 9.0],
            [12.0, 30.0],
            [30.0, 30.0],
            [30.0, -30.0],
            [12.0, -30.0],
            [11.9, -9.0],
        ]),
        hole: None,
    },
    // 06
    KitOutline {
        name: "diamond",
        area_mm2: 2258.0,
        symmetry: PI,
        outer: Loop::Points(&[[0.0, -30.0], [-37.5, 0.0], [0.0, 30.0], [37.5, 0.0]]),
        hole: None,
    },
    // 07
    KitOutline {
        name: "pentagon",
        area_mm2: 2159.0,
        symmetry: TAU / 5.0,
        outer: Loop::Points(&[
            [28.6, -6.4],
            [-0.2, -27.1],
            [-28.6, -6.4],
            [-17.7, 27.2],
            [17.7, 27.2],
        ]),
        hole: None,
    },
    // 08
    KitOutline {
        name: "rectangle",
        area_mm2: 3387.0,
        symmetry: PI,
        outer: Loop::Points(&[[-37.5, -22.5], [-37.5, 22.5], [37.5, 22.5], [37.5, -22.5]]),
        hole: None,
    },
    // 09
    KitOutline {
        name: "flower",
        area_mm2: 2320.0,
        symmetry: FRAC_PI_2,
        outer: Loop::Points(&[
            [-0.7, -30.0],
            [-5.3, -29.1],
            [-11.1, -25.1],
            [-14.1, -20.3],
            [-15.1, -15.0],
            [-20.3, -14.1],
            [-26.1, -10.1],
            [-29.4, -4.5],
            [-30.0, 0.7],
            [-28.9, 5.8],
            [-25.1, 11.1],
            [-20.3, 14.1],
            [-15.0, 15.1],
            [-13.9, 20.8],
            [-10.1, 26.1],
            [-4.5, 29.4],
            [0.7, 30.0],
            [5.8, 28.9],
            [11.1, 25.1],
            [14.1, 20.3],
            [15.1, 15.0],
            [20.8, 13.9],
            [26.1, 10.1],
            [29.4, 4.5],
            [30.0, -0.7],
            [29.1, -5.3],
            [25.1, -11.1],
            [20.3, -14.1],
            [15.0, -15.1],
            [14.1, -20.3],
            [10.1, -26.1],
            [4.5, -29.4],
        ]),
        hole: None,
    },
    // 10
    KitOutline {
        name: "star",
        area_mm2: 1495.0,
        symmetry: TAU / 5.0,
        outer: Loop::Points(&[
            [6.8, -30.3],
            [-8.0, -15.1],
            [-28.8, -18.7],
            [-18.9, 0.0],
            [-28.8, 18.7],
            [-8.0, 15.1],
            [6.8, 30.3],
            [9.8, 9.4],
            [28.8, 0.0],
            [9.8, -9.4],
        ]),
        hole: None,
    },
    // 11
    KitOutline {
        name: "circle",
        area_mm2: 2831.0,
        symmetry: 0.0,
        outer: Loop::Circle {
            radius: 30.0,
            segments: 64,
        },
        hole: None,
    },
    // 12
    KitOutline {
        name: "letter G shape",
        area_mm2: 1601.0,
        symmetry: TAU,
        outer: Loop::Points(&[
            [-7.8, -27.2],
            [-11.3, -25.4],
            [-16.3, -20.9],
            [-20.0, -14.8],
            [-22.0, -8.3],
            [-22.7, -0.9],
            [-22.1, 7.1],
            [-20.9, 12.0],
            [-17.8, 18.3],
            [-12.8, 23.6],
            [-6.1, 27.3],
            [0.7, 28.9],
            [12.7, 28.4],
            [22.7, 24.8],
            [18.0, 14.3],
            [10.8, 17.2],
            [6.0, 18.1],
            [0.2, 17.6],
            [-3.7, 16.1],
            [-6.8, 13.3],
            [-8.7, 10.1],
            [-10.6, 1.4],
            [-9.7, -7.9],
            [-6.5, -14.1],
            [-0.7, -17.5],
            [7.4, -18.1],
            [10.9, -17.5],
            [10.9, -7.1],
            [0.4, -7.0],
            [0.4, 4.1],
            [22.7, 4.1],
            [22.7, -25.8],
            [15.0, -28.0],
            [5.4, -29.1],
            [-1.2, -28.9],
        ]),
        hole: None,
    },
    // 13
    KitOutline {
        name: "letter V shape",
        area_mm2: 1214.0,
        symmetry: TAU,
        outer: Loop::Points(&[
            [-5.2, -28.4],
            [-23.5, 27.9],
            [-11.7, 28.4],
            [-0.1, -8.1],
            [11.6, 28.4],
            [23.5, 27.9],
            [5.1, -28.4],
        ]),
        hole: None,
    },
    // 14
    KitOutline {
        name: "letter E shape",
        area_mm2: 1336.0,
        symmetry: TAU,
        outer: Loop::Points(&[
            [-16.0, -28.4],
            [-16.0, 28.4],
            [16.0, 28.4],
            [16.0, 17.4],
            [-4.2, 17.3],
            [-4.1, 6.7],
            [14.6, 6.7],
            [14.6, -4.4],
            [-4.2, -4.5],
            [-4.2, -17.3],
            [16.0, -17.4],
            [16.0, -28.4],
        ]),
        hole: None,
    },
    // 15
    KitOutline {
        name: "letter L shape",
        area_mm2: 1848.0,
        symmetry: TAU,
        outer: Loop::Points(&[
            [30.0, -30.0],
            [-30.0, -30.0],
            [-30.0, 30.0],
            [-12.0, 30.0],
            [-12.0, -11.9],
            [30.0, -12.0],
        ]),
        hole: None,
    },
    // 16
    KitOutline {
        name: "ring",
        area_mm2: 2331.0,
        symmetry: 0.0,
        outer: Loop::Circle {
            radius: 30.0,
            segments: 64,
        },
        hole: Some(Loop::Circle {
            radius: 12.7,
            segments: 32,
        }),
    },
    // 17
    KitOutline {
        name: "hexagon",
        area_mm2: 2348.0,
        symmetry: TAU / 6.0,
        outer: Loop::Points(&[
            [0.0, -30.0],
            [-26.0, -15.0],
            [-26.0, 15.0],
            [0.0, 30.0],
            [26.0, 15.0],
            [26.0, -15.0],
        ]),
        hole: None,
    },
    // 18
    KitOutline {
        name: "heart",
        area_mm2: 2149.0,
        symmetry: TAU,
        outer: Loop::Points(&[
            [0.0, -26.4],
            [-19.7, -9.8],
            [-26.3, -1.4],
            [-27.9, 2.3],
            [-28.7, 8.8],
            [-27.9, 16.3],
            [-26.2, 20.0],
            [-23.3, 23.2],
            [-18.3, 25.6],
            [-12.0, 26.4],
            [-7.4, 25.3],
            [-3.6, 23.0],
            [0.0, 18.4],
            [3.6, 23.0],
            [7.4, 25.3],
            [12.0, 26.4],
            [18.8, 25.5],
            [23.8, 22.7],
            [26.2, 20.0],
            [27.9, 16.3],
            [28.7, 9.7],
            [27.9, 2.3],
            [26.3, -1.4],
            [20.5, -9.0],
            [11.1, -17.7],
        ]),
        hole: None,
    },
    // 19
    KitOutline {
        name: "letter M shape",
        area_mm2: 2289.0,
        symmetry: TAU,
        outer: Loop::Points(&[
            [-27.0, -28.4],
            [-27.0, 28.4],
            [-12.3, 28.4],
            [0.0, -8.2],
            [12.8, 28.4],
            [27.0, 28.4],
            [27.0, -28.4],
            [15.2, -28.4],
            [15.1, 2.3],
            [4.1, -28.4],
            [-5.0, -28.4],
            [-15.2, 1.8],
            [-15.3, -28.4],
        ]),
        hole: None,
    },
];

#[cfg(test)]
mod tests {
    use super::*;

    fn signed_area(p: &[[f64; 2]]) -> f64 {
        let n = p.len();
        (0..n)
            .map(|i| {
                let (a, b) = (p[i], p[(i + 1) % n]);
                a[0] * b[1] - b[0] * a[1]
            })
            .sum::<f64>()
            / 2.0
    }

    #[test]
    fn outline_areas_match_the_spec() {
        for (i, k) in KIT_OUTLINES.iter().enumerate() {
            let mut area = signed_area(&k.outer.vertices()).abs();
            if let Some(h) = k.hole {
                area -= signed_area(&h.vertices()).abs();
            }
            let rel = (area - k.area_mm2).abs() / k.area_mm2;
            assert!(
                rel < 0.03,
                "shape {i} {}: area {area:.0} vs spec {}",
                k.name,
                k.area_mm2
            );
        }
    }

    #[test]
    fn outlines_fit_the_stated_box() {
        for k in &KIT_OUTLINES {
            for v in k.outer.vertices() {
                assert!(
                    v[0].abs() <= 37.5 + 1e-9 && v[1].abs() <= 30.3 + 1e-9,
                    "{}",
                    k.name
                );
            }
        }
    }
}
