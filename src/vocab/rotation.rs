//! The one rotation convention (spec `tasks.md` §4, `model.md` §7): a set of `n` evenly spaced
//! place rotations, index k ↦ θ = k·2π/n, and the place pose carries a yaw of −θ relative to
//! the pick. The scripted expert labels among [`Rotations::EXPERT`] (36); a network acts among
//! its own `n_rotations` (36 for the original, 12 for `fast`). An index always travels with its
//! set ([`RotIndex`]), so two indices of different sets are never compared as numbers.

use super::Pose;
use serde::{Deserialize, Serialize};
use std::f64::consts::TAU;

/// `n` rotations about the vertical, k·360°/n for k ∈ 0..n.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct Rotations {
    pub n: usize,
}

impl Rotations {
    /// The scripted expert's label set, and the original network's (36 × 10°).
    pub const EXPERT: Rotations = Rotations { n: 36 };

    pub const fn new(n: usize) -> Self {
        Self { n }
    }

    /// θ of index `k`, in radians: k·2π/n.
    pub fn angle(&self, k: usize) -> f64 {
        k as f64 * TAU / self.n as f64
    }

    /// θ of index `k`, in degrees: k·360/n (the angle the query crops are rotated by).
    pub fn angle_deg(&self, k: usize) -> f64 {
        k as f64 * 360.0 / self.n as f64
    }

    /// The index nearest to `theta` radians, `round(θ/(2π/n)) mod n`.
    pub fn nearest(&self, theta: f64) -> RotIndex {
        let step = TAU / self.n as f64;
        let k = ((theta / step).round() as i64).rem_euclid(self.n as i64) as usize;
        RotIndex { k, of: *self }
    }

    /// The place rotation of a pick and a place pose: θ = yaw(pick) − yaw(place) (the original's
    /// p1_theta − p0_theta with θ = −yaw), to the nearest index of this set.
    pub fn of_pair(&self, pick: &Pose, place: &Pose) -> RotIndex {
        self.nearest(pick.yaw() - place.yaw())
    }

    /// Index `k` of this set (`k` is taken modulo `n`).
    pub fn index(&self, k: usize) -> RotIndex {
        RotIndex {
            k: k % self.n.max(1),
            of: *self,
        }
    }
}

/// Index `k` among the rotation set `of`. Equality compares both, so a 36-rotation label and a
/// 12-rotation decision are equal only after [`RotIndex::to_set`] brings them into one set.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct RotIndex {
    pub k: usize,
    pub of: Rotations,
}

impl RotIndex {
    /// θ in radians.
    pub fn angle(&self) -> f64 {
        self.of.angle(self.k)
    }

    /// The nearest index of another set.
    pub fn to_set(&self, set: Rotations) -> RotIndex {
        if set == self.of {
            *self
        } else {
            set.nearest(self.angle())
        }
    }

    /// Whether two indices name the same rotation once both are in the coarser set (the one
    /// with fewer rotations), so a 36-label agrees with a 12-rotation decision 10° beside it
    /// only when both round to the same 30° step.
    pub fn same_rotation(&self, other: &RotIndex) -> bool {
        let coarse = if self.of.n <= other.of.n {
            self.of
        } else {
            other.of
        };
        self.to_set(coarse).k == other.to_set(coarse).k
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_label_is_minus_the_place_yaw() {
        let e = Rotations::EXPERT;
        let pick = Pose::from_yaw([0.5, 0.0, 0.0], 0.0);
        let place = |deg: f64| Pose::from_yaw([0.5, 0.0, 0.0], deg.to_radians());
        assert_eq!(e.of_pair(&pick, &place(-30.0)).k, 3);
        assert_eq!(e.of_pair(&pick, &place(30.0)).k, 33);
        assert_eq!(e.of_pair(&pick, &place(0.0)).k, 0);
        assert_eq!(Rotations::new(12).of_pair(&pick, &place(-30.0)).k, 1);
    }

    #[test]
    fn indices_of_different_sets_compare_only_after_conversion() {
        let expert = Rotations::EXPERT.index(3); // 30°
        let fast = Rotations::new(12).index(1); // 30°
        assert_ne!(
            expert, fast,
            "raw indices of two sets are not the same rotation"
        );
        assert_ne!(expert.k, fast.k);
        assert_eq!(expert.to_set(Rotations::new(12)), fast);
        assert_eq!(fast.to_set(Rotations::EXPERT), expert);
        assert!(expert.same_rotation(&fast) && fast.same_rotation(&expert));
        assert!(!Rotations::EXPERT.index(6).same_rotation(&fast));
        assert!((expert.angle() - fast.angle()).abs() < 1e-12);
    }

    #[test]
    fn angles_wrap_and_match_the_crop_angle() {
        let r = Rotations::new(12);
        assert_eq!(r.index(13).k, 1);
        assert_eq!(r.nearest(-TAU / 12.0).k, 11);
        assert_eq!(r.angle_deg(3), 90.0);
        assert!((r.angle(3) - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    }
}
