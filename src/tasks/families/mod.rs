//! Task families: the code that builds a family's scenes and goals. Variants (colour lists,
//! counts, templates) come from `tasks/*.toml`.

mod align_rope;
mod assembling_kits_seq;
mod packing_boxes_pairs;
mod packing_shapes;
mod put_block_in_bowl;
mod separating_piles;
mod stack_block_pyramid_seq;
mod towers_of_hanoi_seq;

pub use align_rope::{AlignRope, ALIGNMENTS};
pub use assembling_kits_seq::{spatial_word, AssemblingKitsSeq};
pub use packing_boxes_pairs::PackingBoxesPairs;
pub use packing_shapes::PackingShapes;
pub use put_block_in_bowl::PutBlockInBowl;
pub use separating_piles::SeparatingPiles;
pub use stack_block_pyramid_seq::StackBlockPyramidSeq;
pub use towers_of_hanoi_seq::{hanoi_moves, TowersOfHanoiSeq};

use super::config::{Family, VariantConfig};
use super::goal::Goal;
use super::{palette, Slots, Split, TaskError};
use crate::sim::World;
use rand_chacha::ChaCha8Rng;

/// A built scene: its goals and the slot values of its instruction.
pub struct Scene {
    pub goals: Vec<Goal>,
    pub slots: Slots,
    /// Objects of the goals (for `max_steps.per_goal_object`).
    pub goal_objects: usize,
    /// Requests that could not be honoured as asked.
    pub warnings: Vec<String>,
}

/// What a family needs to build a scene.
pub struct SceneContext<'a> {
    pub variant: &'a VariantConfig,
    pub split: Split,
    /// Requested slot values (`cliport run`); empty = the family's own random draws.
    pub request: &'a Slots,
}

/// Builds one family's scenes. `Err(reason)` means this attempt found no room for a required
/// object; the caller empties the world and tries again with the same random stream.
pub trait SceneBuilder: Send + Sync {
    fn build(
        &self,
        world: &mut World,
        rng: &mut ChaCha8Rng,
        ctx: &SceneContext,
    ) -> Result<Scene, String>;
}

/// The builder of a variant's family, with its `[scene]` parameters checked.
pub fn builder_for(v: &VariantConfig) -> Result<Box<dyn SceneBuilder>, TaskError> {
    Ok(match v.family {
        Family::PutBlockInBowl => Box::new(PutBlockInBowl::new(v.scene_params()?)),
        Family::PackingBoxesPairs => Box::new(PackingBoxesPairs::new(v.scene_params()?)),
        Family::PackingShapes => Box::new(PackingShapes::new(v, v.scene_params()?)?),
        Family::StackBlockPyramidSeq => Box::new(StackBlockPyramidSeq::new(v, v.scene_params()?)?),
        Family::TowersOfHanoiSeq => Box::new(TowersOfHanoiSeq::new(v, v.scene_params()?)?),
        Family::AssemblingKitsSeq => Box::new(AssemblingKitsSeq::new(v, v.scene_params()?)?),
        Family::SeparatingPiles => Box::new(SeparatingPiles::new(v, v.scene_params()?)?),
        Family::AlignRope => Box::new(AlignRope::new(v.scene_params()?)),
    })
}

/// A requested colour: the palette spelling, plus a warning when it is not one of the task's
/// colours for this split, or `None` (with a warning) when it is no palette colour at all.
pub(crate) fn requested_colour(
    word: &str,
    list: &[String],
    split: Split,
    warnings: &mut Vec<String>,
) -> Option<String> {
    let pal = palette();
    match pal.canonical(word) {
        Some(c) => {
            if !list.iter().any(|x| x == c) {
                warnings.push(format!(
                    "`{c}` is not one of this task's {split} colours ({}); using it anyway",
                    list.join(", ")
                ));
            }
            Some(c.to_string())
        }
        None => {
            warnings.push(format!(
                "`{word}` is not a colour this benchmark knows ({}); using a random colour instead",
                pal.names().collect::<Vec<_>>().join(", ")
            ));
            None
        }
    }
}

/// A requested shape: its index, with a warning when it is not one of the task's shapes for
/// this split, or `None` (with a warning) when the benchmark knows no such shape.
pub(crate) fn requested_shape(
    name: &str,
    set: &[usize],
    split: Split,
    warnings: &mut Vec<String>,
) -> Option<usize> {
    let pal = palette();
    match super::language::shape_in(name) {
        Some(s) => {
            if !set.contains(&s) {
                warnings.push(format!(
                    "the {} is not one of this task's {split} shapes; using it anyway",
                    pal.shapes[s]
                ));
            }
            Some(s)
        }
        None => {
            warnings.push(format!(
                "`{name}` is not a shape this benchmark knows ({}); using a random one",
                pal.shapes.join(", ")
            ));
            None
        }
    }
}

/// Colours named in a `{colors}`-style value ("blue and yellow", "gray", "red, green"),
/// with a warning per unknown word.
pub(crate) fn requested_colours(
    value: &str,
    list: &[String],
    split: Split,
    warnings: &mut Vec<String>,
) -> Vec<String> {
    let mut out: Vec<String> = Vec::new();
    for w in value
        .split(|c: char| c == ',' || c.is_whitespace())
        .filter(|w| !w.is_empty() && *w != "and")
    {
        if let Some(c) = requested_colour(w, list, split, warnings) {
            if !out.contains(&c) {
                out.push(c);
            }
        }
    }
    out
}

/// RGB of a palette colour name known to be valid (checked when the variant was loaded).
pub(crate) fn rgb(name: &str) -> [u8; 3] {
    palette().rgb(name).unwrap_or([255, 255, 255])
}
