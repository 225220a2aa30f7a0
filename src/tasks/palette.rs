//! Colour and shape vocabulary of the benchmark (`tasks/palette.toml`, spec §9).

use serde::Deserialize;
use std::sync::OnceLock;

#[derive(Debug, Clone, Deserialize)]
struct NamedColor {
    name: String,
    rgb: [u8; 3],
}

#[derive(Debug, Clone, Deserialize)]
struct PaletteFile {
    colors: Vec<NamedColor>,
    aliases: std::collections::BTreeMap<String, String>,
    container: [u8; 3],
    shapes: Vec<String>,
    shape_symmetry_order: Vec<u32>,
}

/// The palette in its fixed order, the container colour, and the kitting shape names.
#[derive(Debug, Clone)]
pub struct Palette {
    colors: Vec<(String, [u8; 3])>,
    aliases: std::collections::BTreeMap<String, String>,
    /// Colour of the brown box.
    pub container: [u8; 3],
    /// Shape names by index.
    pub shapes: Vec<String>,
    symmetry_order: Vec<u32>,
}

impl Palette {
    /// RGB of a palette colour (aliases such as `grey` accepted).
    pub fn rgb(&self, name: &str) -> Option<[u8; 3]> {
        let name = self.canonical(name)?;
        self.colors.iter().find(|(n, _)| n == name).map(|(_, c)| *c)
    }

    /// The palette spelling of a colour word (`grey` → `gray`), if it is one.
    pub fn canonical<'a>(&'a self, word: &'a str) -> Option<&'a str> {
        let w = word.trim();
        if let Some((n, _)) = self.colors.iter().find(|(n, _)| n.eq_ignore_ascii_case(w)) {
            return Some(n);
        }
        let lower = w.to_ascii_lowercase();
        self.aliases.get(&lower).map(|s| s.as_str())
    }

    /// The palette name of an exact RGB (the brown box's material reads as `brown`).
    pub fn name_of(&self, rgb: [u8; 3]) -> Option<&str> {
        if rgb == self.container {
            return self.canonical("brown");
        }
        self.colors
            .iter()
            .find(|(_, c)| *c == rgb)
            .map(|(n, _)| n.as_str())
    }

    /// Colour names in palette order.
    pub fn names(&self) -> impl Iterator<Item = &str> {
        self.colors.iter().map(|(n, _)| n.as_str())
    }

    /// The index of a shape name (case-insensitive, exact).
    pub fn shape_index(&self, name: &str) -> Option<usize> {
        self.shapes
            .iter()
            .position(|s| s.eq_ignore_ascii_case(name.trim()))
    }

    /// Yaw symmetry of a shape in radians (0 = any yaw, 2π = none).
    pub fn shape_symmetry(&self, shape: usize) -> f64 {
        match self.symmetry_order.get(shape).copied().unwrap_or(1) {
            0 => 0.0,
            n => 2.0 * std::f64::consts::PI / n as f64,
        }
    }
}

/// The palette of `tasks/palette.toml` (compiled in).
pub fn palette() -> &'static Palette {
    static PALETTE: OnceLock<Palette> = OnceLock::new();
    PALETTE.get_or_init(|| {
        // The file is part of the build and checked by the tests below.
        let f: PaletteFile = toml::from_str(include_str!("../../tasks/palette.toml"))
            .unwrap_or_else(|e| panic!("tasks/palette.toml is invalid: {e}"));
        Palette {
            colors: f.colors.into_iter().map(|c| (c.name, c.rgb)).collect(),
            aliases: f.aliases,
            container: f.container,
            shapes: f.shapes,
            symmetry_order: f.shape_symmetry_order,
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn palette_matches_the_spec() {
        let p = palette();
        let names: Vec<_> = p.names().collect();
        assert_eq!(
            names,
            [
                "blue", "red", "green", "orange", "yellow", "purple", "pink", "cyan", "brown",
                "white", "gray"
            ]
        );
        assert_eq!(p.rgb("red"), Some([255, 87, 89]));
        assert_eq!(p.rgb("Grey"), Some([186, 176, 172]));
        assert_eq!(p.rgb("gold"), None);
        assert_eq!(p.name_of([255, 87, 89]), Some("red"));
        assert_eq!(p.name_of(p.container), Some("brown"));
        assert_eq!(p.name_of([1, 2, 3]), None);
        assert_eq!(p.shapes.len(), 20);
        assert_eq!(p.shape_index("Letter E shape"), Some(14));
        assert_eq!(p.shape_symmetry(11), 0.0);
        assert!((p.shape_symmetry(3) - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert_eq!(p.symmetry_order.len(), 20);
    }
}
