//! `CliportAgent`: the CLIPort network behind the [`Agent`] trait (spec `model.md` §10,
//! `tasks.md` §4): argmax pixels → world positions with the observed height, place yaw −θ.

use super::{Action, Affordances, Agent, AgentError, Pose};
use crate::clip::ClipTokenizer;
use crate::model::input_grid;
use crate::model::{
    load_cliport, Cliport, Decision, EncodedInstruction, LoadError, LoadReport, ModelConfig,
    StageTimes,
};
use crate::render::{pixel_to_world, Observation, Pixel, OBS_W};
use candle_core::{Device, Tensor};
use std::path::Path;

pub use crate::model::load::BUNDLE_WEIGHTS;
/// The CLIP tokenizer of a bundle folder (the bundled one is used when it is absent).
pub const BUNDLE_TOKENIZER: &str = "tokenizer.json";

/// A CLIPort policy: the network, the CLIP tokenizer and the last act's affordances.
pub struct CliportAgent {
    model: Cliport,
    tokenizer: ClipTokenizer,
    /// The last instruction and its encoding (instructions repeat across an episode).
    cached: Option<(String, EncodedInstruction)>,
    affordances: Option<Affordances>,
    last_times: Option<StageTimes>,
}

impl CliportAgent {
    pub fn new(model: Cliport, tokenizer: ClipTokenizer) -> Self {
        Self {
            model,
            tokenizer,
            cached: None,
            affordances: None,
            last_times: None,
        }
    }

    /// Loads weights (an original `.ckpt` or our safetensors; the preset is detected from the
    /// keys unless `cfg` is given) and the CLIP tokenizer: a bundle folder's own
    /// `model.safetensors` + `tokenizer.json` pair, else the bundled one. The report says how
    /// many CLIP tensors the three copies share.
    pub fn load(path: &Path, cfg: Option<&ModelConfig>) -> Result<(Self, LoadReport), LoadError> {
        let beside = path.with_file_name(BUNDLE_TOKENIZER);
        let tokenizer =
            if path.file_name().is_some_and(|n| n == BUNDLE_WEIGHTS) && beside.is_file() {
                ClipTokenizer::from_file(&beside)
            } else {
                ClipTokenizer::bundled()
            }
            .map_err(|e| LoadError::Tokenizer(e.to_string()))?;
        let (model, report) = load_cliport(path, cfg)?;
        Ok((Self::new(model, tokenizer), report))
    }

    /// An agent on the parity fixtures' formula weights (tests, benchmarks).
    pub fn formula(cfg: &ModelConfig) -> Result<Self, LoadError> {
        let tokenizer =
            ClipTokenizer::bundled().map_err(|e| LoadError::Tokenizer(e.to_string()))?;
        let model = Cliport::formula(cfg).map_err(|e| LoadError::Build {
            path: "formula weights".into(),
            source: e,
        })?;
        Ok(Self::new(model, tokenizer))
    }

    pub fn model(&self) -> &Cliport {
        &self.model
    }

    /// Per-stage wall-clock times of the last act().
    pub fn last_times(&self) -> Option<&StageTimes> {
        self.last_times.as_ref()
    }

    /// The instruction's encoding, computed once per distinct instruction.
    fn encoded(
        &mut self,
        instruction: &str,
    ) -> Result<(EncodedInstruction, std::time::Duration), AgentError> {
        if let Some((s, e)) = &self.cached {
            if s == instruction {
                return Ok((e.clone(), std::time::Duration::ZERO));
            }
        }
        let t = std::time::Instant::now();
        let ids = self
            .tokenizer
            .encode(instruction)
            .map_err(|e| AgentError::Instruction(e.to_string()))?;
        let n = ids.len();
        let tokens = Tensor::from_vec(ids, (1, n), &Device::Cpu).map_err(model_err)?;
        let e = self.model.encode(&tokens).map_err(model_err)?;
        self.cached = Some((instruction.to_string(), e.clone()));
        Ok((e, t.elapsed()))
    }
}

fn model_err(e: candle_core::Error) -> AgentError {
    AgentError::Model(e.to_string())
}

/// The action of a decision: positions by the pixel → world rule with z = the observed height
/// (channel 3 of the HWC input), pick yaw 0, place yaw −k·2π/R.
pub fn decision_to_action(d: &Decision, hwc: &[f32], n_rotations: usize) -> Action {
    let world = |p: Pixel| {
        let (x, y) = pixel_to_world(p);
        let z = hwc
            .get((p.row * OBS_W + p.col) * 6 + 3)
            .copied()
            .unwrap_or(0.0) as f64;
        [x, y, z]
    };
    let theta = d.rot_index as f64 * std::f64::consts::TAU / n_rotations as f64;
    Action {
        pick: Pose::from_yaw(world(d.pick), -0.0),
        place: Pose::from_yaw(world(d.place), -theta),
        pick_px: d.pick,
        place_px: d.place,
        rot_index: d.rot_index,
        pick_confidence: d.pick_confidence,
        place_confidence: d.place_confidence,
    }
}

impl Agent for CliportAgent {
    fn name(&self) -> &str {
        "cliport"
    }

    fn act(&mut self, obs: &Observation, instruction: &str) -> Result<Action, AgentError> {
        super::check_observation(obs)?;
        let (l, encode_time) = self.encoded(instruction)?;
        let hwc = obs.to_input_hwc();
        let stride = self.model.config().obs_stride;
        let input = input_grid::model_input(&hwc, stride).map_err(model_err)?;
        let img = self.model.image_tensor(&input).map_err(model_err)?;
        let times = StageTimes {
            encode_text: encode_time,
            total: encode_time,
            ..Default::default()
        };
        let mut d = self.model.decide(&img, &l, times).map_err(model_err)?;
        // Pixels of the model's grid → pixels of the observation.
        d.pick = input_grid::to_observation(d.pick, stride);
        d.place = input_grid::to_observation(d.place, stride);
        let r = self.model.config().n_rotations;
        let action = decision_to_action(&d, &hwc, r);
        let hw = d.pick_probs.len();
        let place = d.place_probs[d.rot_index * hw..(d.rot_index + 1) * hw].to_vec();
        self.last_times = Some(d.times.clone());
        self.affordances = Some(Affordances {
            pick: input_grid::to_observation_map(&d.pick_probs, stride),
            place: input_grid::to_observation_map(&place, stride),
            place_rot: d.rot_index,
        });
        Ok(action)
    }

    fn affordances(&self) -> Option<&Affordances> {
        self.affordances.as_ref()
    }
}
