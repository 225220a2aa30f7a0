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

/// Loss of logits (flattened in C order) against the distribution `target` (flat index,
/// weight; weights are normalised to sum 1): `(lse − Σ q·x) / n`, which is [`one_hot_ce`] for a
/// single index. `nll` is the cross-entropy −Σ q·log p.
pub fn soft_ce(logits: &Tensor, target: &[(usize, f32)]) -> Result<HeadLoss> {
    let flat = logits.flatten_all()?;
    let n = flat.dim(0)?;
    let total: f32 = target.iter().map(|&(_, w)| w).sum();
    if target.is_empty() || total.is_nan() || total <= 0.0 {
        candle_core::bail!("a soft label needs at least one cell of positive weight");
    }
    if let Some(&(i, _)) = target.iter().find(|&&(i, _)| i >= n) {
        candle_core::bail!("label index {i} outside the {n} logits");
    }
    if target.len() == 1 {
        return one_hot_ce(logits, target[0].0);
    }
    let mut q = vec![0f32; n];
    for &(i, w) in target {
        q[i] += w / total;
    }
    let q = Tensor::from_vec(q, n, logits.device())?;
    let m = flat.max(0)?.detach();
    let lse = (flat.broadcast_sub(&m)?.exp()?.sum_all()?.log()? + &m)?;
    let nll = (lse - (flat * q)?.sum_all()?)?;
    Ok(HeadLoss {
        nll: nll.to_scalar::<f32>()?,
        loss: (nll / n as f64)?,
    })
}

/// Soft pick loss of logits `[H, W]` over weighted cells (`row · W + col`, weight).
pub fn soft_pick_loss(logits: &Tensor, cells: &[(usize, f32)]) -> Result<HeadLoss> {
    logits.dims2()?;
    soft_ce(logits, cells)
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

    #[test]
    fn soft_label_on_one_cell_is_the_one_hot_loss_and_spreads_otherwise() {
        let x = Var::new(&[[1f32, 2.0, -0.5], [0.5, -1.0, 3.0]], &Device::Cpu).unwrap();
        let grad = |l: &HeadLoss| {
            l.loss
                .backward()
                .unwrap()
                .get(&x)
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap()
        };
        let hot = pick_loss(x.as_tensor(), 1, 0).unwrap();
        let soft = soft_pick_loss(x.as_tensor(), &[(3, 2.5)]).unwrap();
        assert_eq!(hot.nll, soft.nll);
        assert_eq!(grad(&hot), grad(&soft));
        // Two cells, equal weight: the NLL is the mean of the two one-hot NLLs, and the
        // gradient is softmax − q.
        let two = soft_pick_loss(x.as_tensor(), &[(1, 1.0), (5, 1.0)]).unwrap();
        let (a, b) = (
            pick_loss(x.as_tensor(), 0, 1).unwrap().nll,
            pick_loss(x.as_tensor(), 1, 2).unwrap().nll,
        );
        assert!(
            (two.nll - (a + b) / 2.0).abs() < 1e-5,
            "{} {a} {b}",
            two.nll
        );
        let v = [1f32, 2.0, -0.5, 0.5, -1.0, 3.0];
        let z: f32 = v.iter().map(|a| a.exp()).sum();
        for (i, g) in grad(&two).iter().enumerate() {
            let q = if i == 1 || i == 5 { 0.5 } else { 0.0 };
            assert!((g - (v[i].exp() / z - q) / 6.0).abs() < 1e-6, "{i}");
        }
        assert!(soft_pick_loss(x.as_tensor(), &[]).is_err());
        assert!(soft_pick_loss(x.as_tensor(), &[(6, 1.0)]).is_err());
    }
}
