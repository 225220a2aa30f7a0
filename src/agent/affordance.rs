//! Affordance maps a learned agent can expose for pictures.

/// Pick and place probability maps of the last `act()`, each row-major `[OBS_H][OBS_W]`.
#[derive(Debug, Clone, PartialEq)]
pub struct Affordances {
    /// Pick probability per heightmap cell.
    pub pick: Vec<f32>,
    /// Place probability per cell for the chosen rotation `place_rot`.
    pub place: Vec<f32>,
    pub place_rot: usize,
}
