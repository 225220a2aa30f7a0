//! `CliportAgent`: the CLIPort network behind the [`Agent`] trait (spec `model.md` §10,
//! `tasks.md` §4): argmax pixels → world positions with the observed height, place yaw −θ.

use super::{Affordances, Agent, AgentError};
use crate::clip::ClipTokenizer;
use crate::model::{
    load_cliport_on, Cliport, Decision, EncodedInstruction, LoadError, LoadReport, ModelConfig,
};
use crate::vocab::{pixel_to_world, Action, Observation, Pixel, Pose, OBS_W};
use candle_core::{Device, Tensor};
use std::path::Path;

pub use crate::bundle::{BUNDLE_TOKENIZER, BUNDLE_WEIGHTS};

/// A CLIPort policy: the network, the CLIP tokenizer and the last act's affordances.
pub struct CliportAgent {
    model: Cliport,
    tokenizer: ClipTokenizer,
    /// The last instruction and its encoding (instructions repeat across an episode).
    cached: Option<(String, EncodedInstruction)>,
    affordances: Option<Affordances>,
}

impl CliportAgent {
    pub fn new(model: Cliport, tokenizer: ClipTokenizer) -> Self {
        Self {
            model,
            tokenizer,
            cached: None,
            affordances: None,
        }
    }

    /// Loads weights (an original `.ckpt` or our safetensors; the preset is detected from the
    /// keys unless `cfg` is given) and the CLIP tokenizer: a bundle folder's own
    /// `model.safetensors` + `tokenizer.json` pair, else the bundled one.
    pub fn load(path: &Path, cfg: Option<&ModelConfig>) -> Result<Self, LoadError> {
        Self::load_reporting(path, cfg, &Device::Cpu).map(|(agent, _)| agent)
    }

    /// [`Self::load`] onto `device` ([`crate::model::load_cliport_on`]), with the load's report
    /// (how many CLIP tensors the three copies share).
    pub fn load_reporting(
        path: &Path,
        cfg: Option<&ModelConfig>,
        device: &Device,
    ) -> Result<(Self, LoadReport), LoadError> {
        let beside = path.with_file_name(BUNDLE_TOKENIZER);
        let tokenizer =
            if path.file_name().is_some_and(|n| n == BUNDLE_WEIGHTS) && beside.is_file() {
                ClipTokenizer::from_file(&beside)
            } else {
                ClipTokenizer::bundled()
            }
            .map_err(LoadError::Tokenizer)?;
        let (model, report) = load_cliport_on(path, cfg, device)?;
        Ok((Self::new(model, tokenizer), report))
    }

    /// An agent on the parity fixtures' formula weights (tests, benchmarks).
    pub fn formula(cfg: &ModelConfig) -> Result<Self, LoadError> {
        let tokenizer = ClipTokenizer::bundled().map_err(LoadError::Tokenizer)?;
        let model = Cliport::formula(cfg).map_err(|e| LoadError::Build {
            path: "formula weights".into(),
            source: e,
        })?;
        Ok(Self::new(model, tokenizer))
    }

    pub fn model(&self) -> &Cliport {
        &self.model
    }

    /// The instruction's encoding by the network's text towers, computed once per distinct
    /// instruction (the last one is kept).
    pub fn encode_instruction(
        &mut self,
        instruction: &str,
    ) -> Result<EncodedInstruction, AgentError> {
        self.encoded(instruction)
    }

    fn encoded(&mut self, instruction: &str) -> Result<EncodedInstruction, AgentError> {
        if let Some((s, e)) = &self.cached {
            if s == instruction {
                return Ok(e.clone());
            }
        }
        let ids = self
            .tokenizer
            .encode(instruction)
            .map_err(AgentError::Instruction)?;
        let n = ids.len();
        let tokens = Tensor::from_vec(ids, (1, n), self.model.device())?;
        let e = self.model.encode(&tokens)?;
        self.cached = Some((instruction.to_string(), e.clone()));
        Ok(e)
    }

    /// The action and the affordance maps of a decision.
    fn answer(&mut self, d: Decision, obs: &Observation) -> Action {
        let action = decision_to_action(&d, obs);
        self.affordances = Some(Affordances {
            place_rot: d.rot.k,
            pick: d.pick_probs,
            place: d.place_map,
        });
        action
    }
}

/// A decision (observation pixels) as an action: pixels → world positions at the observed
/// height, place yaw −θ.
pub fn decision_to_action(d: &Decision, obs: &Observation) -> Action {
    let world = |p: Pixel| {
        let (x, y) = pixel_to_world(p);
        let z = obs
            .height
            .get(p.row * OBS_W + p.col)
            .copied()
            .unwrap_or(0.0) as f64;
        [x, y, z]
    };
    let theta = d.rot.angle();
    Action {
        pick: Pose::from_yaw(world(d.pick), -0.0),
        place: Pose::from_yaw(world(d.place), -theta),
        pick_px: d.pick,
        place_px: d.place,
        rot: d.rot,
        pick_confidence: d.pick_confidence,
        place_confidence: d.place_confidence,
    }
}

#[cfg(feature = "diagnostics")]
impl CliportAgent {
    /// [`Agent::act`] with every stage timed (`cliport bench --stages model`): the same
    /// decision, plus where its time went.
    pub fn act_profiled(
        &mut self,
        obs: &Observation,
        instruction: &str,
    ) -> Result<(Action, crate::diagnostics::StageTimes), AgentError> {
        super::check_observation(obs)?;
        let cached = self.cached.as_ref().is_some_and(|(s, _)| s == instruction);
        let t = std::time::Instant::now();
        let l = self.encoded(instruction)?;
        let encode_text = if cached {
            std::time::Duration::ZERO
        } else {
            t.elapsed()
        };
        let img = self.model.input(obs)?;
        let (d, times) = crate::diagnostics::profile_decide(&self.model, &img, &l, encode_text)?;
        Ok((self.answer(d, obs), times))
    }
}

impl Agent for CliportAgent {
    fn name(&self) -> &str {
        "cliport"
    }

    fn act(&mut self, obs: &Observation, instruction: &str) -> Result<Action, AgentError> {
        super::check_observation(obs)?;
        let l = self.encoded(instruction)?;
        let d = self.model.act(obs, &l)?;
        Ok(self.answer(d, obs))
    }

    fn affordances(&self) -> Option<&Affordances> {
        self.affordances.as_ref()
    }
}
