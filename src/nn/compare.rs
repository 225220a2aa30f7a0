//! How far one tensor is from another — the measures the parity and training tests report:
//! `max|Δ|` and `max|Δ| / max|ref|` (spec `model.md`: parity holds at ≤ 1e-4 of the latter).

use candle_core::{DType, Result, Tensor};

/// `max |t|` over every element (0 for an empty tensor).
pub fn max_abs(t: &Tensor) -> Result<f32> {
    if t.elem_count() == 0 {
        return Ok(0.0);
    }
    t.to_dtype(DType::F32)?.abs()?.max_all()?.to_scalar()
}

/// `max |a − b|`; the shapes must agree.
pub fn max_abs_diff(a: &Tensor, b: &Tensor) -> Result<f32> {
    if a.dims() != b.dims() {
        candle_core::bail!("comparing shapes {:?} and {:?}", a.dims(), b.dims());
    }
    max_abs(&(a.to_dtype(DType::F32)? - b.to_dtype(DType::F32)?)?)
}

/// `max |ours − reference| / max |reference|` (0 when both are all zero; infinite when only the
/// reference is).
pub fn max_rel_diff(ours: &Tensor, reference: &Tensor) -> Result<f32> {
    let d = max_abs_diff(ours, reference)?;
    let m = max_abs(reference)?;
    Ok(if d == 0.0 { 0.0 } else { d / m })
}

/// Test inputs: `shape`'s count of formula values ([`crate::checkpoint::formula_value`]),
/// different for each seed.
#[cfg(test)]
pub fn formula_values(shape: &[usize], seed: u64) -> Vec<f32> {
    let n: usize = shape.iter().product();
    (0..n as u64)
        .map(|i| crate::checkpoint::formula_value("t", &[7, 7], seed * 1_000_003 + i))
        .collect()
}

/// The check every hand-written training kernel passes: `ours` equals `theirs` (candle's
/// op-by-op graph) within 1e-5 relative in value, and in the gradient of each of `vars` for a
/// loss that weights every output differently (weights: [`formula_values`] of `weights_seed`).
#[cfg(test)]
pub fn assert_same_value_and_gradients(
    case: &str,
    ours: &Tensor,
    theirs: &Tensor,
    weights_seed: u64,
    vars: &[(&str, &candle_core::Var)],
) {
    assert_eq!(ours.dims(), theirs.dims(), "{case}");
    let d = max_rel_diff(ours, theirs).unwrap();
    assert!(d < 1e-5, "{case}: value {d}");
    let weights = Tensor::from_vec(
        formula_values(ours.dims(), weights_seed),
        ours.dims(),
        ours.device(),
    )
    .unwrap();
    let grads = |y: &Tensor| {
        (y * &weights)
            .unwrap()
            .sum_all()
            .unwrap()
            .backward()
            .unwrap()
    };
    let (ga, gb) = (grads(ours), grads(theirs));
    for (name, v) in vars {
        let d = max_rel_diff(ga.get(v).unwrap(), gb.get(v).unwrap()).unwrap();
        assert!(d < 1e-5, "{case}: ∂{name} {d}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    #[test]
    fn measures() {
        let r = Tensor::new(&[1f32, -4.0, 2.0], &Device::Cpu).unwrap();
        let o = Tensor::new(&[1f32, -3.0, 2.5], &Device::Cpu).unwrap();
        assert_eq!(max_abs(&r).unwrap(), 4.0);
        assert_eq!(max_abs_diff(&o, &r).unwrap(), 1.0);
        assert_eq!(max_rel_diff(&o, &r).unwrap(), 0.25);
        assert_eq!(max_rel_diff(&r, &r).unwrap(), 0.0);
        let z = Tensor::zeros(3, DType::F32, &Device::Cpu).unwrap();
        assert!(max_rel_diff(&o, &z).unwrap().is_infinite());
        assert!(max_abs_diff(&o, &Tensor::zeros(2, DType::F32, &Device::Cpu).unwrap()).is_err());
    }
}
