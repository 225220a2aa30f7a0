//! Language: filling templates from slot values, and grounding a free instruction to a task
//! and slot values (what `cliport run "<instruction>"` does).

use super::config::{variant, variants, Family, VariantConfig};
use super::template::{Piece, Template};
use super::{palette, Slots, TaskError};

fn parse(template: &str) -> Result<Vec<Piece>, TaskError> {
    Template::parse(template)
        .map(|t| t.pieces())
        .map_err(|e| TaskError::Template {
            template: template.to_string(),
            reason: e.to_string(),
        })
}

/// The placeholder names of a template, in order.
pub fn template_slots(template: &str) -> Result<Vec<String>, TaskError> {
    Ok(parse(template)?
        .into_iter()
        .filter_map(|p| match p {
            Piece::Slot(s) => Some(s),
            Piece::Text(_) => None,
        })
        .collect())
}

/// `template` with every `{slot}` replaced by its value; a slot the goal lacks is an error
/// naming the available ones.
pub fn fill_template(template: &str, slots: &Slots) -> Result<String, TaskError> {
    let mut out = String::new();
    for piece in parse(template)? {
        match piece {
            Piece::Text(t) => out.push_str(&t),
            Piece::Slot(s) => match slots.get(&s) {
                Some(v) => out.push_str(v),
                None => {
                    return Err(TaskError::MissingSlot {
                        template: template.to_string(),
                        slot: s,
                        available: slots.keys().cloned().collect(),
                    })
                }
            },
        }
    }
    Ok(out)
}

/// Lower case, single spaces, no trailing full stop.
pub fn normalize(text: &str) -> String {
    let words: Vec<&str> = text.split_whitespace().collect();
    words
        .join(" ")
        .to_lowercase()
        .trim_end_matches(['.', '!', '?', ' '])
        .to_string()
}

/// Slot values if `instruction` is `template` with some text in each placeholder
/// (case and spacing ignored).
pub fn match_template(template: &str, instruction: &str) -> Option<Slots> {
    let pieces: Vec<Piece> = parse(&normalize(template)).ok()?;
    let text = normalize(instruction);
    let mut slots = Slots::new();
    if match_pieces(&pieces, &text, &mut slots) {
        Some(slots)
    } else {
        None
    }
}

fn match_pieces(pieces: &[Piece], text: &str, slots: &mut Slots) -> bool {
    match pieces.split_first() {
        None => text.is_empty(),
        Some((Piece::Text(t), rest)) => text
            .strip_prefix(t.as_str())
            .is_some_and(|r| match_pieces(rest, r, slots)),
        Some((Piece::Slot(name), rest)) => {
            // Try every non-empty prefix as the slot value, shortest first.
            for (end, _) in text
                .char_indices()
                .skip(1)
                .chain(std::iter::once((text.len(), ' ')))
            {
                let value = text[..end].trim();
                if value.is_empty() {
                    continue;
                }
                if match_pieces(rest, &text[end..], slots) {
                    slots.insert(name.clone(), value.to_string());
                    return true;
                }
            }
            false
        }
    }
}

/// The task an instruction that names no task runs (when it is a candidate).
pub const DEFAULT_TASK: &str = "packing-boxes-pairs-seen-colors";

/// What an instruction asks for.
#[derive(Debug, Clone, PartialEq)]
pub struct Grounding {
    /// The task variant to run.
    pub task: String,
    /// Slot values to build the scene with (empty = the task's own random goal).
    pub slots: Slots,
    /// Things the user should know (no template matched, …).
    pub warnings: Vec<String>,
}

/// The task whose templates match `instruction` and the slot values it names. With `task` given,
/// only that task is considered. An instruction no template matches is grounded by keywords
/// (colours, shape names, "bowl", "box"), else the default task runs its own random goal; both
/// with a warning.
pub fn ground_instruction(instruction: &str, task: Option<&str>) -> Result<Grounding, TaskError> {
    let candidates: Vec<&VariantConfig> = match task {
        Some(name) => vec![variant(name)?],
        None => variants().iter().collect(),
    };
    let mut best: Option<(&VariantConfig, Slots, usize)> = None;
    for v in &candidates {
        let plausible = |s: &Slots| s.get("shape").is_none_or(|v| shape_in(v).is_some());
        if let Some(slots) = v
            .templates()
            .filter_map(|t| match_template(t, instruction))
            .find(plausible)
        {
            // Prefer the variant whose evaluation colours include the colours named (in the
            // colour slots: "the darker brown side" names a place, not a colour).
            let named: Vec<String> = slots
                .iter()
                .filter(|(k, _)| k.contains("color"))
                .flat_map(|(_, v)| colour_words(v))
                .collect();
            let fit = named.iter().filter(|c| v.colors.test.contains(c)).count();
            if best.as_ref().is_none_or(|b| fit > b.2) {
                best = Some((v, slots, fit));
            }
        }
    }
    if let Some((v, slots, _)) = best {
        return Ok(Grounding {
            task: v.name.clone(),
            slots,
            warnings: vec![],
        });
    }
    if let Some((v, slots)) = by_keywords(instruction, &candidates) {
        return Ok(Grounding {
            task: v.name.clone(),
            warnings: vec![format!(
                "no template of `{}` matches \"{instruction}\" exactly; understood it by keywords as \"{}\"",
                v.name,
                fill_template(&v.template, &slots).unwrap_or_else(|_| v.template.clone())
            )],
            slots,
        });
    }
    // The default scene: the benchmark's first task (the README's main example), else the
    // first candidate.
    let v = candidates
        .iter()
        .find(|v| v.name == DEFAULT_TASK)
        .or(candidates.first())
        .copied()
        .ok_or_else(|| TaskError::UnknownTask {
            name: String::new(),
            valid: super::task_names(),
        })?;
    let mut examples: Vec<String> = candidates
        .iter()
        .map(|v| format!("\"{}\"", v.template))
        .collect();
    examples.dedup();
    Ok(Grounding {
        task: v.name.clone(),
        slots: Slots::new(),
        warnings: vec![format!(
            "no task template matches \"{instruction}\"; running a default `{}` scene with its own goal. Instructions look like: {}",
            v.name,
            examples.join(", ")
        )],
    })
}

/// Palette colours named in a text, in order (aliases mapped).
pub fn colour_words(text: &str) -> Vec<String> {
    let pal = palette();
    words(text)
        .filter_map(|w| pal.canonical(&w).map(|c| c.to_string()))
        .collect()
}

fn words(text: &str) -> impl Iterator<Item = String> + '_ {
    text.split(|c: char| !c.is_alphanumeric())
        .filter(|w| !w.is_empty())
        .map(|w| w.to_lowercase())
}

/// The longest kitting shape name in the text (also without the trailing " shape").
pub fn shape_in(text: &str) -> Option<usize> {
    let t = format!(" {} ", words(text).collect::<Vec<_>>().join(" "));
    let pal = palette();
    let mut best: Option<(usize, usize)> = None;
    for (i, name) in pal.shapes.iter().enumerate() {
        let full = name.to_lowercase();
        let short = full.trim_end_matches(" shape").to_string();
        for cand in [full, short] {
            if t.contains(&format!(" {cand} ")) && best.is_none_or(|b| cand.len() > b.1) {
                best = Some((i, cand.len()));
            }
        }
    }
    best.map(|b| b.0)
}

fn by_keywords<'a>(
    instruction: &str,
    candidates: &[&'a VariantConfig],
) -> Option<(&'a VariantConfig, Slots)> {
    let ws: Vec<String> = words(instruction).collect();
    let has = |w: &str| ws.iter().any(|x| x == w || x.strip_suffix('s') == Some(w));
    let colours = colour_words(instruction);
    let find = |f: Family| candidates.iter().copied().find(|v| v.family == f);
    let mut slots = Slots::new();
    if has("bowl") {
        let v = find(Family::PutBlockInBowl)?;
        // The colour right before "bowl" is the bowl's; the first other colour the blocks'.
        let pal = palette();
        let mut bowl = None;
        for (k, w) in ws.iter().enumerate() {
            if (w == "bowl" || w == "bowls") && k > 0 {
                bowl = pal.canonical(&ws[k - 1]).map(str::to_string);
            }
        }
        if let Some(b) = &bowl {
            slots.insert("bowl_color".into(), b.clone());
        }
        if let Some(p) = colours.iter().find(|c| Some(*c) != bowl.as_ref()) {
            slots.insert("pick_color".into(), p.clone());
        }
        return Some((v, slots));
    }
    // The step-by-step and push families by their own words; colour slots as named in order.
    let families = [
        (
            has("hole") || has("kit"),
            Family::AssemblingKitsSeq,
            ["pick_color", ""],
        ),
        (
            has("pile") || has("push"),
            Family::SeparatingPiles,
            ["block_color", "square_color"],
        ),
        (
            has("ring") || has("hanoi"),
            Family::TowersOfHanoiSeq,
            ["pick_color", ""],
        ),
        (
            has("pyramid"),
            Family::StackBlockPyramidSeq,
            ["pick_color", ""],
        ),
    ];
    for (hit, family, keys) in families {
        if !hit {
            continue;
        }
        if let Some(v) = find(family) {
            for (key, c) in keys.iter().zip(&colours) {
                if !key.is_empty() {
                    slots.insert(key.to_string(), c.clone());
                }
            }
            if family == Family::AssemblingKitsSeq {
                if let Some(sh) = shape_in(instruction) {
                    slots.insert("shape".into(), palette().shapes[sh].clone());
                }
            }
            return Some((v, slots));
        }
    }
    if let Some(s) = shape_in(instruction) {
        if let Some(v) = find(Family::PackingShapes) {
            slots.insert("shape".into(), palette().shapes[s].clone());
            return Some((v, slots));
        }
    }
    if has("box") || has("pack") || has("block") {
        let v = find(Family::PackingBoxesPairs)?;
        let relevant: Vec<String> = colours
            .into_iter()
            .filter(|c| c != "brown" || !has("box"))
            .collect();
        if !relevant.is_empty() {
            slots.insert("colors".into(), join_colours(&relevant));
        }
        return Some((v, slots));
    }
    None
}

/// "a", "a and b", "a, b and c".
pub fn join_colours(cs: &[String]) -> String {
    match cs {
        [] => String::new(),
        [a] => a.clone(),
        _ => format!("{} and {}", cs[..cs.len() - 1].join(", "), cs[cs.len() - 1]),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn slots(pairs: &[(&str, &str)]) -> Slots {
        pairs
            .iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect()
    }

    #[test]
    fn fill_replaces_and_reports_missing_slots() {
        let s = slots(&[("colors", "blue and yellow")]);
        assert_eq!(
            fill_template("pack all the {colors} blocks into the brown box", &s).unwrap(),
            "pack all the blue and yellow blocks into the brown box"
        );
        let e = fill_template("put the {pick_color} blocks", &s)
            .unwrap_err()
            .to_string();
        assert!(e.contains("pick_color") && e.contains("colors"), "{e}");
        assert!(fill_template("oops {colors", &s).is_err());
        assert!(fill_template("oops colors}", &s).is_err());
    }

    #[test]
    fn templates_match_in_both_directions() {
        let t = "put the {pick_color} blocks in a {bowl_color} bowl";
        let got = match_template(t, "Put the  red blocks in a GREEN bowl.").unwrap();
        assert_eq!(
            got,
            slots(&[("pick_color", "red"), ("bowl_color", "green")])
        );
        assert_eq!(
            fill_template(t, &got).unwrap(),
            "put the red blocks in a green bowl"
        );
        assert!(match_template(t, "put the red blocks in a green box").is_none());
        let got = match_template(
            "pack all the {colors} blocks into the brown box",
            "pack all the blue and gray blocks into the brown box",
        )
        .unwrap();
        assert_eq!(got["colors"], "blue and gray");
    }

    #[test]
    fn grounding_finds_the_family_and_the_named_things() {
        let g = ground_instruction("pack the gray blocks in the brown box", None).unwrap();
        assert_eq!(g.task, "packing-boxes-pairs-seen-colors");
        assert_eq!(g.slots["colors"], "gray");
        assert!(g.warnings.is_empty());
        let g = ground_instruction("put the pink blocks in a white bowl", None).unwrap();
        assert_eq!(
            g.task, "put-block-in-bowl-unseen-colors",
            "unseen colours pick the unseen variant"
        );
        let g = ground_instruction("pack the heart in the brown box", None).unwrap();
        assert_eq!(
            (g.task.as_str(), g.slots["shape"].as_str()),
            ("packing-shapes", "heart")
        );
        let g =
            ground_instruction("could you drop the blue cube into the yellow bowl", None).unwrap();
        assert_eq!(g.task, "put-block-in-bowl-seen-colors");
        assert_eq!(
            g.slots,
            slots(&[("pick_color", "blue"), ("bowl_color", "yellow")])
        );
        assert_eq!(g.warnings.len(), 1);
        // The step-by-step and push families by their own words.
        for (text, task) in [
            (
                "shove the red pile onto the green square",
                "separating-piles-seen-colors",
            ),
            (
                "hanoi: the red ring goes right",
                "towers-of-hanoi-seq-seen-colors",
            ),
            (
                "the red heart belongs in its hole",
                "assembling-kits-seq-seen-colors",
            ),
            (
                "build a pyramid starting with red",
                "stack-block-pyramid-seq-seen-colors",
            ),
        ] {
            let g = ground_instruction(text, None).unwrap();
            assert_eq!(g.task, task, "{text}");
            assert_eq!(g.warnings.len(), 1, "{text}");
        }
        let g = ground_instruction("the red heart belongs in its hole", None).unwrap();
        assert_eq!(g.slots, slots(&[("pick_color", "red"), ("shape", "heart")]));
        let g = ground_instruction("sing a song", None).unwrap();
        assert!(
            g.slots.is_empty() && g.warnings[0].contains("no task template"),
            "{g:?}"
        );
        assert_eq!(g.task, DEFAULT_TASK);
        assert!(ground_instruction("x", Some("no-such-task")).is_err());
    }

    #[test]
    fn shape_names_are_found_longest_first() {
        assert_eq!(
            shape_in("pack the letter E shape in the brown box"),
            Some(14)
        );
        assert_eq!(shape_in("pack the letter e in the box"), Some(14));
        assert_eq!(shape_in("pack the square"), Some(3));
        assert_eq!(shape_in("pack the ring"), Some(16));
        assert_eq!(shape_in("pack the thing"), None);
    }
}
