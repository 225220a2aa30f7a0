//! The training losses (spec `model.md` §12, `tasks.md` §15.2): cross-entropy of a one-hot
//! label against the softmax over **all** entries of a head, as the mean over entries of
//! −label·log-softmax (the usual cross-entropy divided by the number of entries).

use candle_core::{Result, Tensor};

/// A head's loss and its plain negative log-likelihood −log p[target].
#[derive(Debug, Clone)]
pub struct HeadLoss {
    /// The differentiable loss (nll / number of entries).
    pub loss: Tensor,
    pub nll: f32,
}

/// Loss of logits (any shape, flattened in C order) against the one-hot at flat index `target`.
pub fn one_hot_ce(logits: &Tensor, target: usize) -> Result<HeadLoss> {
    let flat = logits.flatten_all()?;
    let n = flat.dim(0)?;
    if target >= n {
        candle_core::bail!("label index {target} outside the {n} logits");
    }
    let m = flat.max(0)?.detach();
    let lse = (flat.broadcast_sub(&m)?.exp()?.sum_all()?.log()? + &m)?;
    let nll = (lse - flat.get(target)?)?;
    Ok(HeadLoss {
        nll: nll.to_scalar::<f32>()?,
        loss: (nll / n as f64)?,
    })
}

/// Pick loss of logits `[H, W]` at (row, col).
pub fn pick_loss(logits: &Tensor, row: usize, col: usize) -> Result<HeadLoss> {
    let (_, w) = logits.dims2()?;
    one_hot_ce(logits, row * w + col)
}

/// Place loss of logits `[R, H, W]` at (rotation, row, col).
pub fn place_loss(logits: &Tensor, rot: usize, row: usize, col: usize) -> Result<HeadLoss> {
    let (_, h, w) = logits.dims3()?;
    one_hot_ce(logits, (rot * h + row) * w + col)
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    #[test]
    fn matches_log_softmax_and_its_gradient_is_softmax_minus_label() {
        let x = Var::new(&[[1f32, 2.0], [0.5, -1.0]], &Device::Cpu).unwrap();
        let l = pick_loss(x.as_tensor(), 1, 0).unwrap();
        let v = [1f32, 2.0, 0.5, -1.0];
        let lse = v.iter().map(|a| a.exp()).sum::<f32>().ln();
        assert!((l.nll - (lse - 0.5)).abs() < 1e-6);
        let g = l.loss.backward().unwrap();
        let g = g
            .get(&x)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1::<f32>()
            .unwrap();
        for (i, gi) in g.iter().enumerate() {
            let want = (v[i].exp() / lse.exp() - if i == 2 { 1.0 } else { 0.0 }) / 4.0;
            assert!((gi - want).abs() < 1e-6);
        }
        assert!(pick_loss(x.as_tensor(), 2, 0).is_err());
    }
}
