//! AdamW (decoupled weight decay) whose state can be saved and restored, so `--resume`
//! continues with the same moments. With `weight_decay = 0` it is the original's Adam.

use candle_core::backprop::GradStore;
use candle_core::{CpuStorage, InplaceOp2, Layout, Result, Tensor, Var};
use std::cell::RefCell;
use std::collections::HashMap;

/// Hyper-parameters.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AdamWParams {
    pub lr: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    pub weight_decay: f64,
}

impl Default for AdamWParams {
    /// The original's optimiser: Adam, learning rate 1e-4, no weight decay.
    fn default() -> Self {
        Self {
            lr: 1e-4,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 0.0,
        }
    }
}

struct Slot {
    name: String,
    var: Var,
    m: Vec<f32>,
    v: Vec<f32>,
}

/// The optimiser over named variables.
pub struct AdamW {
    slots: Vec<Slot>,
    params: AdamWParams,
    t: u64,
}

impl AdamW {
    pub fn set_lr(&mut self, lr: f64) {
        self.params.lr = lr;
    }

    pub fn new(vars: Vec<(String, Var)>, params: AdamWParams) -> Result<Self> {
        let slots = vars
            .into_iter()
            .map(|(name, var)| {
                let n = var.elem_count();
                Ok(Slot {
                    name,
                    var,
                    m: vec![0.0; n],
                    v: vec![0.0; n],
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            slots,
            params,
            t: 0,
        })
    }

    pub fn params(&self) -> &AdamWParams {
        &self.params
    }

    /// Updates taken so far.
    pub fn steps(&self) -> u64 {
        self.t
    }

    /// One update from the gradients (variables without a gradient keep their value and moments).
    /// One fused pass per variable over its values, moments and gradient (the same f32
    /// arithmetic, in the same order, as the tensor expression in the tests).
    pub fn step(&mut self, grads: &GradStore) -> Result<()> {
        self.step_sum(&[grads])
    }

    /// One update from the sum of several gradient stores (the shards of one batch, each
    /// holding its part of the batch's mean loss), summed in the order given.
    pub fn step_sum(&mut self, stores: &[&GradStore]) -> Result<()> {
        self.t += 1;
        let p = self.params;
        let k = Coefficients {
            bc1: (1.0 - p.beta1.powi(self.t as i32)) as f32,
            bc2: (1.0 - p.beta2.powi(self.t as i32)) as f32,
            b1: p.beta1 as f32,
            b2: p.beta2 as f32,
            c1: (1.0 - p.beta1) as f32,
            c2: (1.0 - p.beta2) as f32,
            lr: p.lr as f32,
            eps: p.eps as f32,
            decay: (1.0 - p.lr * p.weight_decay) as f32,
        };
        for s in &mut self.slots {
            let mut parts = stores.iter().filter_map(|g| g.get(s.var.as_tensor()));
            let Some(first) = parts.next() else {
                continue;
            };
            // The shards' gradients summed (one shard: the gradient itself, not a copy).
            let mut g = first.clone();
            for part in parts {
                if part.dims() != g.dims() {
                    candle_core::bail!("gradients of `{}` disagree in size", s.name);
                }
                g = (g + part)?;
            }
            if g.elem_count() != s.m.len() {
                candle_core::bail!(
                    "gradient of `{}` has {} values for {}",
                    s.name,
                    g.elem_count(),
                    s.m.len()
                );
            }
            let update = Update {
                m: RefCell::new(&mut s.m),
                v: RefCell::new(&mut s.v),
                k,
            };
            s.var.as_tensor().inplace_op2(&g.contiguous()?, &update)?;
        }
        Ok(())
    }

    /// The moments as named tensors (`m.<name>`, `v.<name>`).
    pub fn state(&self) -> HashMap<String, Tensor> {
        let mut out = HashMap::new();
        for s in &self.slots {
            let t = s.var.as_tensor();
            for (kind, data) in [("m", &s.m), ("v", &s.v)] {
                if let Ok(x) = Tensor::from_slice(data, t.shape(), t.device()) {
                    out.insert(format!("{kind}.{}", s.name), x);
                }
            }
        }
        out
    }

    /// Restores moments saved by [`Self::state`] after `t` updates; every variable must have
    /// both moments with its shape.
    pub fn restore(&mut self, state: &HashMap<String, Tensor>, t: u64) -> Result<()> {
        for s in &mut self.slots {
            for (kind, slot) in [("m", &mut s.m), ("v", &mut s.v)] {
                let key = format!("{kind}.{}", s.name);
                match state.get(&key) {
                    Some(x) if x.dims() == s.var.dims() => {
                        *slot = x
                            .to_dtype(candle_core::DType::F32)?
                            .flatten_all()?
                            .to_vec1()?
                    }
                    Some(x) => candle_core::bail!(
                        "optimiser state `{key}` has shape {:?}, expected {:?}",
                        x.dims(),
                        s.var.dims()
                    ),
                    None => candle_core::bail!(
                        "optimiser state has no `{key}`: the checkpoint is of another model"
                    ),
                }
            }
        }
        self.t = t;
        Ok(())
    }
}

/// The scalars of one step's update.
#[derive(Debug, Clone, Copy)]
struct Coefficients {
    /// Bias corrections `1 − β₁ᵗ`, `1 − β₂ᵗ`.
    bc1: f32,
    bc2: f32,
    b1: f32,
    b2: f32,
    /// `1 − β₁`, `1 − β₂`.
    c1: f32,
    c2: f32,
    lr: f32,
    eps: f32,
    /// `1 − lr · weight_decay`.
    decay: f32,
}

/// One variable's update, in its own storage (no copy of the parameters or the gradient):
/// the moments from the gradient, then `θ ← θ·decay − lr · m̂ / (√v̂ + ε)`.
struct Update<'a> {
    m: RefCell<&'a mut Vec<f32>>,
    v: RefCell<&'a mut Vec<f32>>,
    k: Coefficients,
}

impl InplaceOp2 for Update<'_> {
    fn name(&self) -> &'static str {
        "cliport-adamw"
    }

    fn cpu_fwd(
        &self,
        s1: &mut CpuStorage,
        l1: &Layout,
        s2: &CpuStorage,
        l2: &Layout,
    ) -> Result<()> {
        let (CpuStorage::F32(theta), CpuStorage::F32(g)) = (s1, s2) else {
            candle_core::bail!("adamw: parameters and gradients must be f32");
        };
        let (Some((t0, t1)), Some((g0, g1))) = (l1.contiguous_offsets(), l2.contiguous_offsets())
        else {
            candle_core::bail!("adamw: parameters and gradients must be contiguous");
        };
        let (theta, g) = (&mut theta[t0..t1], &g[g0..g1]);
        let (mut m, mut v) = (self.m.borrow_mut(), self.v.borrow_mut());
        if g.len() != theta.len() || m.len() != theta.len() || v.len() != theta.len() {
            candle_core::bail!("adamw: {} gradient values for {}", g.len(), theta.len());
        }
        let k = self.k;
        for (((x, m), v), g) in theta.iter_mut().zip(m.iter_mut()).zip(v.iter_mut()).zip(g) {
            *m = *m * k.b1 + *g * k.c1;
            *v = *v * k.b2 + (*g * *g) * k.c2;
            let update = (*m / k.bc1) / ((*v / k.bc2).sqrt() + k.eps);
            *x = *x * k.decay - update * k.lr;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    #[test]
    fn minimises_a_quadratic_and_restores() {
        let x = Var::new(&[3f32, -2.0], &Device::Cpu).unwrap();
        let mut opt = AdamW::new(
            vec![("x".into(), x.clone())],
            AdamWParams {
                lr: 0.1,
                ..Default::default()
            },
        )
        .unwrap();
        for _ in 0..200 {
            let loss = x.as_tensor().sqr().unwrap().sum_all().unwrap();
            opt.step(&loss.backward().unwrap()).unwrap();
        }
        let v = x.as_tensor().to_vec1::<f32>().unwrap();
        assert!(v.iter().all(|a| a.abs() < 0.05), "{v:?}");
        let state = opt.state();
        let mut other = AdamW::new(vec![("x".into(), x.clone())], *opt.params()).unwrap();
        other.restore(&state, opt.steps()).unwrap();
        assert_eq!(other.steps(), 200);
        assert!(other.restore(&HashMap::new(), 0).is_err());
    }

    /// The op-by-op AdamW update the fused loop replaces.
    fn reference_update(
        x: &Tensor,
        m: &Tensor,
        v: &Tensor,
        g: &Tensor,
        p: AdamWParams,
        t: i32,
    ) -> (Tensor, Tensor, Tensor) {
        let bc1 = 1.0 - p.beta1.powi(t);
        let bc2 = 1.0 - p.beta2.powi(t);
        let m = ((m * p.beta1).unwrap() + (g * (1.0 - p.beta1)).unwrap()).unwrap();
        let v = ((v * p.beta2).unwrap() + (g.sqr().unwrap() * (1.0 - p.beta2)).unwrap()).unwrap();
        let update =
            ((&m / bc1).unwrap() / ((&v / bc2).unwrap().sqrt().unwrap() + p.eps).unwrap()).unwrap();
        let theta = (x * (1.0 - p.lr * p.weight_decay)).unwrap();
        ((theta - (update * p.lr).unwrap()).unwrap(), m, v)
    }

    #[test]
    fn fused_update_equals_the_tensor_expression() {
        use crate::nn::compare::{max_abs, max_abs_diff};
        let dev = Device::Cpu;
        let init: Vec<f32> = (0..50).map(|i| ((i * 7 % 13) as f32 - 6.0) / 3.0).collect();
        let x = Var::from_vec(init.clone(), (5, 10), &dev).unwrap();
        let p = AdamWParams {
            lr: 3e-3,
            weight_decay: 0.1,
            eps: 1e-12,
            ..Default::default()
        };
        let mut opt = AdamW::new(vec![("x".into(), x.clone())], p).unwrap();
        let mut rx = Tensor::from_vec(init, (5, 10), &dev).unwrap();
        let mut rm = rx.zeros_like().unwrap();
        let mut rv = rx.zeros_like().unwrap();
        for t in 1..=5 {
            // loss = Σ x³ / 3 + Σ x: gradient x² + 1 (computed by candle).
            let xt = x.as_tensor();
            let loss = ((xt.powf(3.0).unwrap().sum_all().unwrap() / 3.0).unwrap()
                + xt.sum_all().unwrap())
            .unwrap();
            let g = (rx.sqr().unwrap() + 1.0).unwrap();
            opt.step(&loss.backward().unwrap()).unwrap();
            (rx, rm, rv) = reference_update(&rx, &rm, &rv, &g, p, t);
            let d = max_abs_diff(x.as_tensor(), &rx).unwrap();
            let scale = max_abs(&rx).unwrap();
            assert!(d <= 1e-5 * scale, "step {t}: {d}");
        }
        let st = opt.state();
        assert!(max_abs_diff(&st["m.x"], &rm).unwrap() < 1e-5);
    }
}
