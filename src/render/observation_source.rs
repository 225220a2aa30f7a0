//! What the agent sees of the simulated tabletop: the top-down maps of vertical ray casts
//! ([`WorldView::observe`], the default) or the original benchmark's path, three simulated
//! RealSense D415 RGB-D renders fused into the maps ([`CameraRig`]). Only the observation
//! changes; the scripted expert, the primitives and the rewards read the world as before.
//! Both are deterministic: the same world gives the same observation bit for bit.

use super::camera_rig::CameraRig;
use super::view::WorldView;
use crate::cameras::Frame;
use crate::sim::World;
use crate::vocab::Observation;
use serde::{Deserialize, Serialize};

/// Which observation the agent gets.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum ObservationSource {
    /// The top-down colour and height maps of vertical ray casts (spec §3).
    #[default]
    #[serde(rename = "topdown")]
    TopDown,
    /// The three D415 cameras ([`crate::cameras::CameraSet::ravens_d415`]) rendered and
    /// fused by the original's rules.
    #[serde(rename = "cameras")]
    Cameras,
}

impl ObservationSource {
    /// The names [`std::str::FromStr`] accepts.
    pub const NAMES: [&'static str; 2] = ["topdown", "cameras"];

    pub fn as_str(self) -> &'static str {
        match self {
            Self::TopDown => "topdown",
            Self::Cameras => "cameras",
        }
    }
}

impl std::fmt::Display for ObservationSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A name that is not an [`ObservationSource`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown observation `{0}`; expected `topdown` or `cameras`")]
pub struct UnknownObservation(pub String);

impl std::str::FromStr for ObservationSource {
    type Err = UnknownObservation;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.trim() {
            "topdown" | "top-down" => Ok(Self::TopDown),
            "cameras" => Ok(Self::Cameras),
            other => Err(UnknownObservation(other.to_string())),
        }
    }
}

/// Makes the observations of one [`ObservationSource`].
#[derive(Debug, Clone, PartialEq)]
pub enum Observer {
    TopDown,
    Cameras(CameraRig),
}

impl Observer {
    pub fn new(source: ObservationSource) -> Self {
        match source {
            ObservationSource::TopDown => Self::TopDown,
            ObservationSource::Cameras => Self::Cameras(CameraRig::ravens_d415()),
        }
    }

    pub fn source(&self) -> ObservationSource {
        match self {
            Self::TopDown => ObservationSource::TopDown,
            Self::Cameras(_) => ObservationSource::Cameras,
        }
    }

    /// The camera rig, for [`ObservationSource::Cameras`].
    pub fn rig(&self) -> Option<&CameraRig> {
        match self {
            Self::TopDown => None,
            Self::Cameras(rig) => Some(rig),
        }
    }

    /// The agent's observation of `world`.
    pub fn observe(&self, world: &World) -> Observation {
        match self {
            Self::TopDown => world.observe(),
            Self::Cameras(rig) => rig.observe(world),
        }
    }

    /// [`Self::observe`] and, through cameras, the frames it was fused from (`None` for the
    /// top-down maps).
    pub fn observe_with_frames(&self, world: &World) -> (Observation, Option<Vec<Frame>>) {
        match self {
            Self::TopDown => (world.observe(), None),
            Self::Cameras(rig) => {
                let (obs, frames) = rig.observe_with_frames(world);
                (obs, Some(frames))
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_and_print() {
        for name in ObservationSource::NAMES {
            let s: ObservationSource = name.parse().unwrap();
            assert_eq!(s.to_string(), name);
            assert_eq!(serde_json::to_string(&s).unwrap(), format!("\"{name}\""));
        }
        let e = "lidar".parse::<ObservationSource>().unwrap_err();
        assert!(e.to_string().contains("lidar") && e.to_string().contains("cameras"));
        assert_eq!(ObservationSource::default(), ObservationSource::TopDown);
    }
}
