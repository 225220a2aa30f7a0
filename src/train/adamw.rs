//! AdamW (decoupled weight decay) whose state can be saved and restored, so `--resume`
//! continues with the same moments. With `weight_decay = 0` it is the original's Adam.

use candle_core::backprop::GradStore;
use candle_core::{Result, Tensor, Var};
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
    m: Tensor,
    v: Tensor,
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
                let m = var.zeros_like()?;
                let v = var.zeros_like()?;
                Ok(Slot { name, var, m, v })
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
    pub fn step(&mut self, grads: &GradStore) -> Result<()> {
        self.t += 1;
        let p = self.params;
        let bc1 = 1.0 - p.beta1.powi(self.t as i32);
        let bc2 = 1.0 - p.beta2.powi(self.t as i32);
        for s in &mut self.slots {
            let Some(g) = grads.get(s.var.as_tensor()) else {
                continue;
            };
            // Gradients carry the graph of the step that made them: the moments must not, or
            // every step's graph stays alive through them (memory grows without bound).
            let g = g.detach();
            s.m = ((&s.m * p.beta1)? + (&g * (1.0 - p.beta1))?)?.detach();
            s.v = ((&s.v * p.beta2)? + (g.sqr()? * (1.0 - p.beta2))?)?.detach();
            let update = ((&s.m / bc1)? / ((&s.v / bc2)?.sqrt()? + p.eps)?)?;
            let theta = (s.var.as_tensor() * (1.0 - p.lr * p.weight_decay))?;
            s.var.set(&(theta - (update * p.lr)?)?)?;
        }
        Ok(())
    }

    /// The moments as named tensors (`m.<name>`, `v.<name>`).
    pub fn state(&self) -> HashMap<String, Tensor> {
        let mut out = HashMap::new();
        for s in &self.slots {
            out.insert(format!("m.{}", s.name), s.m.clone());
            out.insert(format!("v.{}", s.name), s.v.clone());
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
                    Some(x) if x.dims() == s.var.dims() => *slot = x.clone(),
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
}
