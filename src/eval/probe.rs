//! The grounding probe (`cliport probe`): does the language reach the pick?
//!
//! On the scripted expert's states of a task's episodes, the learned pick network is asked
//! twice per state:
//! - with the instruction as given: is its pick (the argmax of the pick map) on an object the
//!   instruction names and that is still to be placed (`named_share`)?
//! - with the instruction's pick slot (colours, or the shape) exchanged for others present in
//!   the scene: is the pick now on an object of the *newly* named kind (`exchanged_share`)? A
//!   network that ignores the language keeps picking the old objects (`exchanged_old_share`).
//!
//! It also measures where along the semantic stream the exchange stops mattering: for each
//! traced stage, the root-mean-square change of its features between the two instructions over
//! their spread (standard deviation), averaged over the states. The expert's action then
//! advances the episode, so the states are those of the expert demonstrations.

use super::error::EvalError;
use crate::agent::CliportAgent;
use crate::env::Env;
use crate::model::input_grid;
use crate::model::two_stream::pick_from_logits;
use crate::render::WorldView;
use crate::sim::{ObjectId, World};
use crate::tasks::language::{colour_words, join_colours};
use crate::tasks::{fill_template, split_seeds, ObjectLabel, Slots, Split};
use candle_core::Tensor;
use rand::seq::{IndexedRandom, SliceRandom};
use rand::SeedableRng;
use serde::Serialize;
use std::collections::BTreeMap;

/// The semantic-stream stages whose sensitivity the probe reports, in network order.
pub const PROBE_STAGES: &[&str] = &[
    "conv1",
    "up1",
    "lat_fusion1",
    "up2",
    "lat_fusion2",
    "up3",
    "lat_fusion3",
    "lat_fusion4",
    "lat_fusion5",
    "lat_fusion6",
    "semantic_out",
];

/// One task's probe result.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct ProbeRow {
    pub task: String,
    pub episodes: usize,
    /// Expert states probed.
    pub states: usize,
    /// Share of states whose pick is on a pending goal object of the instruction as given.
    pub named_share: f64,
    /// States where an exchange was possible (another colour or shape of the pick's kind in
    /// the scene).
    pub exchanged_states: usize,
    /// Share of those whose pick, with the exchanged instruction, is on a newly named object.
    pub exchanged_share: f64,
    /// Share of those whose pick, with the exchanged instruction, stays on an originally named
    /// object.
    pub exchanged_old_share: f64,
    /// Per stage ([`PROBE_STAGES`]): mean of rms(feature change) / std(features).
    pub sensitivity: BTreeMap<String, f64>,
    /// Mean standard deviation of the spatial and semantic streams' pick logits: which one
    /// dominates the sum.
    pub spatial_logit_spread: f64,
    pub semantic_logit_spread: f64,
}

/// What the probe runs.
#[derive(Debug, Clone)]
pub struct ProbeRequest {
    pub tasks: Vec<String>,
    pub episodes: usize,
    pub split: Split,
    pub first_seed: Option<u64>,
}

/// An instruction with its pick slot exchanged, and the objects it now names.
#[derive(Debug, Clone, PartialEq)]
pub struct Exchange {
    pub instruction: String,
    /// Objects matching the new pick slot.
    pub targets: Vec<ObjectId>,
    /// Objects matching the old pick slot.
    pub old: Vec<ObjectId>,
}

/// The slot that names what is picked, for the families whose instructions name it.
fn pick_slot(slots: &Slots) -> Option<(&'static str, bool)> {
    for (key, colour) in [("colors", true), ("pick_color", true), ("shape", false)] {
        if slots.contains_key(key) {
            return Some((key, colour));
        }
    }
    None
}

/// The movable objects of `world` with their labels.
fn labelled(world: &World) -> Vec<(ObjectId, ObjectLabel)> {
    world
        .objects()
        .into_iter()
        .filter(|&id| !world.is_fixed(id))
        .filter_map(|id| ObjectLabel::of(world, id).map(|l| (id, l)))
        .collect()
}

/// The exchange of `template`'s pick slot in `slots` for colours (or a shape) of other objects
/// present in `world`, chosen with `rng`; `None` when the instruction names no pick slot, its
/// goal objects are gone, or the scene holds nothing else of their kind. `pending` are the
/// current goal's objects still to be placed.
pub fn exchange_instruction(
    template: &str,
    slots: &Slots,
    world: &World,
    pending: &[ObjectId],
    rng: &mut rand_chacha::ChaCha8Rng,
) -> Option<Exchange> {
    let (key, is_colour) = pick_slot(slots)?;
    let value = slots.get(key)?;
    let objects = labelled(world);
    let goal_kind = objects
        .iter()
        .find(|(id, _)| pending.contains(id))
        .map(|(_, l)| l.kind.clone())?;
    let mut new_slots = slots.clone();
    let (targets, old): (Vec<ObjectId>, Vec<ObjectId>) = if is_colour {
        let named = colour_words(value);
        if named.is_empty() {
            return None;
        }
        let mut others: Vec<String> = objects
            .iter()
            .filter(|(_, l)| l.kind == goal_kind)
            .filter_map(|(_, l)| l.colour.clone())
            .filter(|c| !named.contains(c))
            .collect();
        others.sort();
        others.dedup();
        if others.is_empty() {
            return None;
        }
        others.shuffle(rng);
        others.truncate(named.len());
        new_slots.insert(key.to_string(), join_colours(&others));
        let pick = |cs: &[String]| {
            objects
                .iter()
                .filter(|(_, l)| l.kind == goal_kind)
                .filter(|(_, l)| l.colour.as_ref().is_some_and(|c| cs.contains(c)))
                .map(|(id, _)| *id)
                .collect::<Vec<_>>()
        };
        (pick(&others), pick(&named))
    } else {
        let mut others: Vec<String> = objects
            .iter()
            .map(|(_, l)| l.kind.clone())
            .filter(|k| *k != goal_kind && crate::tasks::palette().shapes.contains(k))
            .collect();
        others.sort();
        others.dedup();
        let new = others.choose(rng)?.clone();
        new_slots.insert(key.to_string(), new.clone());
        let pick = |k: &str| {
            objects
                .iter()
                .filter(|(_, l)| l.kind == k)
                .map(|(id, _)| *id)
                .collect::<Vec<_>>()
        };
        (pick(&new), pick(&goal_kind))
    };
    let instruction = fill_template(template, &new_slots).ok()?;
    Some(Exchange {
        instruction,
        targets,
        old,
    })
}

/// rms(a − b) / std(a) over every element (0 when `a` is constant and equal to `b`).
fn relative_change(a: &Tensor, b: &Tensor) -> candle_core::Result<f64> {
    let a = a.flatten_all()?.to_vec1::<f32>()?;
    let b = b.flatten_all()?.to_vec1::<f32>()?;
    let n = a.len().max(1) as f64;
    let mean = a.iter().map(|&x| x as f64).sum::<f64>() / n;
    let var = a.iter().map(|&x| (x as f64 - mean).powi(2)).sum::<f64>() / n;
    let d2 = a
        .iter()
        .zip(&b)
        .map(|(&x, &y)| (x as f64 - y as f64).powi(2))
        .sum::<f64>()
        / n;
    Ok(if d2 == 0.0 {
        0.0
    } else {
        d2.sqrt() / var.sqrt().max(1e-12)
    })
}

fn std_of(t: &Tensor) -> candle_core::Result<f64> {
    let v = t.flatten_all()?.to_vec1::<f32>()?;
    let n = v.len().max(1) as f64;
    let mean = v.iter().map(|&x| x as f64).sum::<f64>() / n;
    Ok((v.iter().map(|&x| (x as f64 - mean).powi(2)).sum::<f64>() / n).sqrt())
}

/// One pass of the pick network: the pick pixel (observation grid) and the traced stages.
struct PickTrace {
    pick: crate::vocab::Pixel,
    stages: BTreeMap<String, Tensor>,
}

fn pick_traced(
    agent: &mut CliportAgent,
    img: &Tensor,
    instruction: &str,
) -> Result<PickTrace, EvalError> {
    let enc = agent.encode_instruction(instruction)?;
    let model = agent.model();
    let bn = model.config().bn_mode;
    let stride = model.config().obs_stride;
    let mut stages = BTreeMap::new();
    let logits = model
        .attention
        .forward_modes(img, &enc.attention, &[bn], &mut |_, name, t| {
            stages.insert(name.to_string(), t.clone());
        })?
        .pop()
        .ok_or_else(|| candle_core::Error::Msg("no pick logits".into()))?;
    let (pick, _, _) = pick_from_logits(&logits)?;
    Ok(PickTrace {
        pick: input_grid::to_observation(pick, stride),
        stages,
    })
}

/// The object a pick at `px` touches (the segmentation's owner of that cell).
fn object_at(seg: &[Option<ObjectId>], px: crate::vocab::Pixel) -> Option<ObjectId> {
    seg.get(px.row * crate::vocab::OBS_W + px.col)
        .copied()
        .flatten()
}

/// Probes one task on `episodes` expert episodes of `split` (seeds as `eval` draws them).
pub fn probe_task(
    agent: &mut CliportAgent,
    task: &str,
    episodes: usize,
    split: Split,
    first_seed: Option<u64>,
    progress: &mut dyn FnMut(),
) -> Result<ProbeRow, EvalError> {
    if episodes == 0 {
        return Err(EvalError::NoEpisodes(0));
    }
    let mut env = Env::new(task, split).map_err(|e| EvalError::Task {
        task: task.to_string(),
        message: e.to_string(),
    })?;
    let template = env.task().default_template();
    let (mut states, mut named_hits, mut exch, mut exch_hits, mut exch_old) = (0, 0, 0, 0, 0);
    let mut sens: BTreeMap<String, (f64, usize)> = BTreeMap::new();
    let (mut spatial_spread, mut semantic_spread) = (0.0, 0.0);
    for seed in split_seeds(split, episodes, first_seed) {
        env.reset(seed).map_err(|e| EvalError::Episode {
            task: task.to_string(),
            seed,
            message: e.to_string(),
        })?;
        for step in 0..env.task().max_steps() {
            if env.task().done() {
                break;
            }
            let obs = env.observe();
            let instruction = env.instruction();
            let slots = env.task().slots();
            let pending = env.task().pending_goal_objects(env.world());
            let seg = env.world().segmentation();
            let img = agent.model().input(&obs)?;
            let given = pick_traced(agent, &img, &instruction)?;
            states += 1;
            if object_at(&seg, given.pick).is_some_and(|id| pending.contains(&id)) {
                named_hits += 1;
            }
            if let (Some(a), Some(b)) = (
                given.stages.get("spatial_out"),
                given.stages.get("semantic_out"),
            ) {
                spatial_spread += std_of(a)?;
                semantic_spread += std_of(b)?;
            }
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(
                seed.wrapping_mul(1_000_003).wrapping_add(step as u64),
            );
            let same_template = fill_template(&template, &slots).ok() == Some(instruction.clone());
            let exchange = same_template
                .then(|| exchange_instruction(&template, &slots, env.world(), &pending, &mut rng))
                .flatten();
            if let Some(x) = exchange {
                let other = pick_traced(agent, &img, &x.instruction)?;
                exch += 1;
                let held = object_at(&seg, other.pick);
                if held.is_some_and(|id| x.targets.contains(&id)) {
                    exch_hits += 1;
                }
                if held.is_some_and(|id| x.old.contains(&id)) {
                    exch_old += 1;
                }
                for name in PROBE_STAGES {
                    if let (Some(a), Some(b)) = (given.stages.get(*name), other.stages.get(*name)) {
                        let d = relative_change(a, b)?;
                        let e = sens.entry(name.to_string()).or_insert((0.0, 0));
                        e.0 += d;
                        e.1 += 1;
                    }
                }
            }
            match env.oracle_action() {
                Some(action) => {
                    if env.step(&action).done {
                        break;
                    }
                }
                None => break,
            }
        }
        progress();
    }
    let share = |hits: usize, of: usize| {
        if of == 0 {
            0.0
        } else {
            hits as f64 / of as f64
        }
    };
    Ok(ProbeRow {
        task: task.to_string(),
        episodes,
        states,
        named_share: share(named_hits, states),
        exchanged_states: exch,
        exchanged_share: share(exch_hits, exch),
        exchanged_old_share: share(exch_old, exch),
        sensitivity: sens
            .into_iter()
            .map(|(k, (s, n))| (k, s / n.max(1) as f64))
            .collect(),
        spatial_logit_spread: spatial_spread / states.max(1) as f64,
        semantic_logit_spread: semantic_spread / states.max(1) as f64,
    })
}

/// Probes every task of `req`.
pub fn run_probe(
    agent: &mut CliportAgent,
    req: &ProbeRequest,
    progress: &mut dyn FnMut(),
) -> Result<Vec<ProbeRow>, EvalError> {
    if req.tasks.is_empty() {
        return Err(EvalError::NoTasks {
            valid: crate::tasks::task_names().join(", "),
        });
    }
    let valid = crate::tasks::task_names();
    if let Some(bad) = req.tasks.iter().find(|t| !valid.contains(t)) {
        return Err(EvalError::UnknownTask {
            name: bad.clone(),
            valid: valid.join(", "),
        });
    }
    req.tasks
        .iter()
        .map(|t| probe_task(agent, t, req.episodes, req.split, req.first_seed, progress))
        .collect()
}

/// The probe's rows as a Markdown table (shares in %, the sensitivity of a few stages).
pub fn probe_table(rows: &[ProbeRow]) -> String {
    let stages = ["up3", "lat_fusion3", "lat_fusion6", "semantic_out"];
    let mut s = String::from("| task | states | picked named | exchanged: new | exchanged: old |");
    for st in stages {
        s.push_str(&format!(" Δ {st} |"));
    }
    s.push_str(" logit spread spatial / semantic |\n|---|---|---|---|---|");
    for _ in stages {
        s.push_str("---|");
    }
    s.push_str("---|\n");
    for r in rows {
        s.push_str(&format!(
            "| {} | {} | {:.1} % | {:.1} % | {:.1} % |",
            r.task,
            r.states,
            100.0 * r.named_share,
            100.0 * r.exchanged_share,
            100.0 * r.exchanged_old_share
        ));
        for st in stages {
            match r.sensitivity.get(st) {
                Some(v) => s.push_str(&format!(" {v:.3} |")),
                None => s.push_str(" — |"),
            }
        }
        s.push_str(&format!(
            " {:.2} / {:.2} |\n",
            r.spatial_logit_spread, r.semantic_logit_spread
        ));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tasks::make_task_in;

    fn scene(task: &str, seed: u64) -> (Box<dyn crate::tasks::Task>, World) {
        let mut t = make_task_in(task, Split::Val).unwrap();
        let mut w = World::new();
        t.reset(&mut w, seed).unwrap();
        (t, w)
    }

    #[test]
    fn an_exchange_names_other_colours_present_and_their_blocks() {
        for task in [
            "packing-boxes-pairs-seen-colors",
            "put-block-in-bowl-seen-colors",
        ] {
            let mut done = 0;
            for seed in [1u64, 3, 5, 7, 9] {
                let (t, w) = scene(task, seed);
                let pending = t.pending_goal_objects(&w);
                let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
                let Some(x) =
                    exchange_instruction(&t.default_template(), &t.slots(), &w, &pending, &mut rng)
                else {
                    continue;
                };
                done += 1;
                assert_ne!(x.instruction, t.instruction(), "{task} {seed}");
                assert!(!x.targets.is_empty(), "{task} {seed}");
                for id in &pending {
                    assert!(x.old.contains(id), "{task} {seed}: goal object not old");
                    assert!(!x.targets.contains(id), "{task} {seed}: goal object new");
                }
                // The new instruction's colours are those of its targets.
                let named = colour_words(&x.instruction);
                for id in &x.targets {
                    let c = ObjectLabel::of(&w, *id).unwrap().colour.unwrap();
                    assert!(named.contains(&c), "{task} {seed}: {c} not in {named:?}");
                }
            }
            assert!(done >= 3, "{task}: only {done} scenes allowed an exchange");
        }
    }

    #[test]
    fn a_shape_exchange_names_another_shape_of_the_scene() {
        let (t, w) = scene("packing-shapes", 1);
        let pending = t.pending_goal_objects(&w);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
        let x = exchange_instruction(&t.default_template(), &t.slots(), &w, &pending, &mut rng)
            .expect("packing-shapes scenes hold other shapes");
        let shape = &t.slots()["shape"];
        assert!(!x.instruction.contains(shape.as_str()), "{}", x.instruction);
        assert!(x.old.iter().all(|id| pending.contains(id)));
        assert!(!x.targets.is_empty());
    }

    /// The probe on a tiny network (the `fast` shapes with formula weights): it visits every
    /// state of the expert's episodes, exchanges the instruction where the scene allows, and
    /// sees the exchange change the decoder where language enters (and nothing before it).
    #[test]
    fn the_probe_runs_on_a_tiny_network_over_the_expert_states() {
        let mut agent = CliportAgent::formula(&crate::model::ModelConfig::fast()).unwrap();
        let row = probe_task(
            &mut agent,
            "packing-boxes-pairs-seen-colors",
            2,
            Split::Val,
            None,
            &mut || {},
        )
        .unwrap();
        // The expert's own episodes: as many states as its actions.
        let mut env = Env::new("packing-boxes-pairs-seen-colors", Split::Val).unwrap();
        let mut steps = 0;
        for seed in split_seeds(Split::Val, 2, None) {
            env.reset(seed).unwrap();
            while let Some(a) = env.oracle_action() {
                steps += 1;
                if env.step(&a).done {
                    break;
                }
            }
        }
        assert_eq!(row.states, steps);
        assert!(row.exchanged_states > 0 && row.exchanged_states <= row.states);
        for share in [
            row.named_share,
            row.exchanged_share,
            row.exchanged_old_share,
        ] {
            assert!((0.0..=1.0).contains(&share), "{row:?}");
        }
        assert!(row.exchanged_share + row.exchanged_old_share <= 1.0 + 1e-12);
        // Language enters after conv1: conv1 is blind to it, up1 is not.
        assert_eq!(row.sensitivity["conv1"], 0.0, "{row:?}");
        assert!(row.sensitivity["up1"] > 0.0, "{row:?}");
        assert_eq!(row.sensitivity.len(), PROBE_STAGES.len());
        assert!(row.spatial_logit_spread > 0.0 && row.semantic_logit_spread > 0.0);
    }

    #[test]
    fn relative_change_is_zero_for_equal_features_and_scale_free() {
        let a = Tensor::new(&[1f32, 2., 3., 4.], &candle_core::Device::Cpu).unwrap();
        assert_eq!(relative_change(&a, &a).unwrap(), 0.0);
        let b = (&a + 1.0).unwrap();
        let d = relative_change(&a, &b).unwrap();
        let (a10, b10) = ((&a * 10.0).unwrap(), (&b * 10.0).unwrap());
        assert!((relative_change(&a10, &b10).unwrap() - d).abs() < 1e-9);
        assert!((d - 1.0 / 1.25f64.sqrt()).abs() < 1e-6, "{d}");
    }
}
