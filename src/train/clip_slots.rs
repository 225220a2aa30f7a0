//! The slot rule of a tabletop CLIP: two instructions that differ in one slot (the pick
//! colour, the bowl colour, one of the colours to pack, the shape) must get sentence features
//! that differ — cosine at most [`SLOT_RULE_MAX_COSINE`]. A sentence feature that keeps only
//! the bowl colour, say, leaves the pick network nothing to tell the blocks apart by.

use crate::clip::{Clip, ClipTokenizer};
use crate::tasks::palette;
use candle_core::{Device, Result, Tensor};
use serde::Serialize;

/// The largest cosine two one-slot-apart instructions may have.
pub const SLOT_RULE_MAX_COSINE: f64 = 0.5;

/// One slot's cosines over its instruction pairs.
#[derive(Debug, Clone, Serialize, PartialEq)]
pub struct SlotCosines {
    /// `pick colour`, `bowl colour`, `packed colour` or `shape`.
    pub slot: String,
    pub pairs: usize,
    pub mean: f64,
    pub max: f64,
    /// The pair with the largest cosine.
    pub worst: (String, String),
}

/// The instruction pairs of each slot, every pair differing in that slot alone: the tasks'
/// own templates over the palette's colours and the kitting shapes.
pub fn slot_pairs() -> Vec<(&'static str, Vec<(String, String)>)> {
    let pal = palette();
    let colours: Vec<String> = pal.names().map(str::to_string).collect();
    let n = colours.len();
    let c = |i: usize| colours[i % n].as_str();
    let mut pick = Vec::new();
    let mut bowl = Vec::new();
    let mut packed = Vec::new();
    for i in 0..n {
        for j in 0..n {
            if i == j {
                continue;
            }
            // The third colour: one other than both.
            let k = (0..n).find(|&k| k != i && k != j).unwrap_or(0);
            pick.push((
                format!("put the {} blocks in a {} bowl", c(i), c(k)),
                format!("put the {} blocks in a {} bowl", c(j), c(k)),
            ));
            bowl.push((
                format!("put the {} blocks in a {} bowl", c(k), c(i)),
                format!("put the {} blocks in a {} bowl", c(k), c(j)),
            ));
            packed.push((
                format!(
                    "pack all the {} and {} blocks into the brown box",
                    c(i),
                    c(k)
                ),
                format!(
                    "pack all the {} and {} blocks into the brown box",
                    c(j),
                    c(k)
                ),
            ));
        }
    }
    let shapes = &pal.shapes;
    let mut shape = Vec::new();
    for (i, a) in shapes.iter().enumerate() {
        for b in shapes.iter().skip(i + 1) {
            shape.push((
                format!("pack the {a} in the brown box"),
                format!("pack the {b} in the brown box"),
            ));
        }
    }
    vec![
        ("pick colour", pick),
        ("bowl colour", bowl),
        ("packed colour", packed),
        ("shape", shape),
    ]
}

fn feature(clip: &Clip, tok: &ClipTokenizer, text: &str) -> Result<Vec<f32>> {
    let ids = tok
        .encode(text)
        .map_err(|e| candle_core::Error::Msg(e.to_string()))?;
    let n = ids.len();
    let t = Tensor::from_vec(ids, (1, n), &Device::Cpu)?;
    clip.encode_text_feature(&t)?
        .flatten_all()?
        .to_vec1::<f32>()
}

fn cosine(a: &[f32], b: &[f32]) -> f64 {
    let dot: f64 = a.iter().zip(b).map(|(&x, &y)| x as f64 * y as f64).sum();
    let na: f64 = a.iter().map(|&x| (x as f64).powi(2)).sum::<f64>().sqrt();
    let nb: f64 = b.iter().map(|&x| (x as f64).powi(2)).sum::<f64>().sqrt();
    dot / (na * nb).max(1e-30)
}

/// The cosines of every slot's pairs ([`slot_pairs`]) under `clip`'s text tower.
pub fn slot_cosines(clip: &Clip, tok: &ClipTokenizer) -> Result<Vec<SlotCosines>> {
    let mut cache = std::collections::HashMap::<String, Vec<f32>>::new();
    let mut get = |t: &str| -> Result<Vec<f32>> {
        if let Some(f) = cache.get(t) {
            return Ok(f.clone());
        }
        let f = feature(clip, tok, t)?;
        cache.insert(t.to_string(), f.clone());
        Ok(f)
    };
    let mut out = Vec::new();
    for (slot, pairs) in slot_pairs() {
        let (mut sum, mut max, mut worst) =
            (0.0, f64::NEG_INFINITY, (String::new(), String::new()));
        for (a, b) in &pairs {
            let c = cosine(&get(a)?, &get(b)?);
            sum += c;
            if c > max {
                max = c;
                worst = (a.clone(), b.clone());
            }
        }
        out.push(SlotCosines {
            slot: slot.to_string(),
            pairs: pairs.len(),
            mean: sum / pairs.len().max(1) as f64,
            max,
            worst,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_pair_differs_in_exactly_one_word_run() {
        for (slot, pairs) in slot_pairs() {
            assert!(pairs.len() >= 10, "{slot}: {} pairs", pairs.len());
            for (a, b) in &pairs {
                assert_ne!(a, b, "{slot}");
                let (wa, wb): (Vec<&str>, Vec<&str>) =
                    (a.split(' ').collect(), b.split(' ').collect());
                let prefix = wa.iter().zip(&wb).take_while(|(x, y)| x == y).count();
                let suffix = wa
                    .iter()
                    .rev()
                    .zip(wb.iter().rev())
                    .take_while(|(x, y)| x == y)
                    .count();
                // Everything outside one contiguous run of words is shared.
                assert!(
                    prefix + suffix + 4 >= wa.len().max(wb.len()),
                    "{slot}: {a} / {b}"
                );
            }
        }
    }

    #[test]
    fn cosine_is_one_for_parallel_and_zero_for_orthogonal_vectors() {
        assert!((cosine(&[1.0, 2.0], &[2.0, 4.0]) - 1.0).abs() < 1e-12);
        assert!(cosine(&[1.0, 0.0], &[0.0, 3.0]).abs() < 1e-12);
    }
}
