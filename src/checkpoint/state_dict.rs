//! `StateDict`: named tensors in file order, whatever file they came from, with the operations a
//! loader needs (upcast, prefix selection, key/shape check, `VarBuilder`, save).

use super::error::{CheckpointError, WrongShape};
use candle_core::{DType, Device, Tensor};
use candle_nn::VarBuilder;
use std::collections::{HashMap, HashSet};
use std::path::Path;

/// Named tensors, in the order the file lists them; `origin` names the file for messages.
#[derive(Clone, Debug, Default)]
pub struct StateDict {
    entries: Vec<(String, Tensor)>,
    index: HashMap<String, usize>,
    origin: String,
}

impl StateDict {
    /// A state dict from (key, tensor) pairs; a repeated key keeps its last tensor.
    pub fn new(entries: Vec<(String, Tensor)>, origin: impl Into<String>) -> Self {
        let mut sd = Self {
            entries: Vec::with_capacity(entries.len()),
            index: HashMap::new(),
            origin: origin.into(),
        };
        for (k, t) in entries {
            sd.insert(k, t);
        }
        sd
    }

    /// Add or replace one tensor.
    pub fn insert(&mut self, key: String, tensor: Tensor) {
        match self.index.get(&key) {
            Some(&i) => self.entries[i].1 = tensor,
            None => {
                self.index.insert(key.clone(), self.entries.len());
                self.entries.push((key, tensor));
            }
        }
    }

    /// Where the tensors came from (a path, or a description).
    pub fn origin(&self) -> &str {
        &self.origin
    }

    pub fn len(&self) -> usize {
        self.entries.len()
    }

    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }

    pub fn get(&self, key: &str) -> Option<&Tensor> {
        self.index.get(key).map(|&i| &self.entries[i].1)
    }

    /// Keys in file order.
    pub fn keys(&self) -> impl Iterator<Item = &str> {
        self.entries.iter().map(|(k, _)| k.as_str())
    }

    /// (key, tensor) pairs in file order.
    pub fn iter(&self) -> impl Iterator<Item = (&str, &Tensor)> {
        self.entries.iter().map(|(k, t)| (k.as_str(), t))
    }

    /// Floating-point tensors (f16, bf16, f64, ...) become f32; integer tensors stay as they are
    /// (released CLIPort checkpoints hold the frozen CLIP parts in float16).
    pub fn upcast_f32(self) -> Result<Self, CheckpointError> {
        let origin = self.origin.clone();
        let entries = self
            .entries
            .into_iter()
            .map(|(k, t)| {
                let t = if t.dtype().is_float() && t.dtype() != DType::F32 {
                    t.to_dtype(DType::F32)?
                } else {
                    t
                };
                Ok((k, t))
            })
            .collect::<Result<Vec<_>, CheckpointError>>()?;
        Ok(Self::new(entries, origin))
    }

    /// The tensors under `prefix.` with the prefix removed (`""` keeps everything); an error
    /// lists the top-level prefixes present when nothing matches.
    pub fn with_prefix(&self, prefix: &str) -> Result<Self, CheckpointError> {
        if prefix.is_empty() {
            return Ok(self.clone());
        }
        let p = format!("{}.", prefix.trim_end_matches('.'));
        let entries: Vec<(String, Tensor)> = self
            .iter()
            .filter_map(|(k, t)| k.strip_prefix(&p).map(|s| (s.to_string(), t.clone())))
            .collect();
        if entries.is_empty() {
            return Err(CheckpointError::NotFound {
                path: self.origin.clone().into(),
                what: format!(
                    "no tensor key starts with {p:?}; the keys start with: {}",
                    self.prefixes(3).join(", ")
                ),
            });
        }
        Ok(Self::new(entries, format!("{} [{prefix}]", self.origin)))
    }

    /// Distinct key prefixes of up to `depth` dot-separated parts, in file order.
    pub fn prefixes(&self, depth: usize) -> Vec<String> {
        let mut seen = HashSet::new();
        let mut out = Vec::new();
        for k in self.keys() {
            let p: Vec<&str> = k.split('.').take(depth).collect();
            let p = p.join(".");
            if seen.insert(p.clone()) {
                out.push(p);
            }
        }
        out
    }

    /// Compare with the keys and shapes a model needs; `[]` is a scalar. One error lists every
    /// missing, unexpected and wrong-shape key.
    pub fn check(&self, expected: &[(String, Vec<usize>)]) -> Result<(), CheckpointError> {
        let want: HashSet<&str> = expected.iter().map(|(k, _)| k.as_str()).collect();
        let mut missing = Vec::new();
        let mut wrong_shape = Vec::new();
        for (k, shape) in expected {
            match self.get(k) {
                None => missing.push((k.clone(), shape.clone())),
                Some(t) if t.dims() != shape.as_slice() => wrong_shape.push(WrongShape {
                    key: k.clone(),
                    expected: shape.clone(),
                    found: t.dims().to_vec(),
                }),
                Some(_) => {}
            }
        }
        let unexpected: Vec<String> = self
            .keys()
            .filter(|k| !want.contains(k))
            .map(String::from)
            .collect();
        if missing.is_empty() && unexpected.is_empty() && wrong_shape.is_empty() {
            Ok(())
        } else {
            Err(CheckpointError::Mismatch {
                source_name: self.origin.clone(),
                missing,
                unexpected,
                wrong_shape,
            })
        }
    }

    /// A `VarBuilder` over these tensors (converted to `dtype` on `device` when read).
    pub fn into_var_builder(self, dtype: DType, device: &Device) -> VarBuilder<'static> {
        let map: HashMap<String, Tensor> = self.entries.into_iter().collect();
        VarBuilder::from_tensors(map, dtype, device)
    }

    /// Write as one safetensors file (temp file + rename: nothing half-written on failure).
    pub fn save_safetensors(&self, path: &Path) -> Result<(), CheckpointError> {
        self.save_safetensors_with(path, HashMap::new())
    }

    /// As [`Self::save_safetensors`], with header metadata (string pairs).
    pub fn save_safetensors_with(
        &self,
        path: &Path,
        metadata: HashMap<String, String>,
    ) -> Result<(), CheckpointError> {
        let map = self
            .entries
            .iter()
            .map(|(k, t)| (k.clone(), t.clone()))
            .collect();
        super::write_safetensors(path, &map, metadata)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sd() -> StateDict {
        let t = |dims: &[usize]| Tensor::zeros(dims, DType::F16, &Device::Cpu).unwrap();
        StateDict::new(
            vec![
                ("a.x.weight".into(), t(&[2, 3])),
                ("a.y".into(), t(&[4])),
                ("b.z".into(), t(&[])),
            ],
            "test",
        )
    }

    #[test]
    fn check_lists_every_problem() {
        let expected = vec![
            ("a.x.weight".to_string(), vec![3, 2]),
            ("a.y".to_string(), vec![4]),
            ("c.w".to_string(), vec![1]),
            ("c.v".to_string(), vec![]),
        ];
        match sd().check(&expected) {
            Err(CheckpointError::Mismatch {
                missing,
                unexpected,
                wrong_shape,
                ..
            }) => {
                assert_eq!(missing.len(), 2);
                assert_eq!(unexpected, vec!["b.z".to_string()]);
                assert_eq!(wrong_shape[0].key, "a.x.weight");
                assert_eq!(wrong_shape[0].found, vec![2, 3]);
            }
            other => panic!("expected a mismatch, got {other:?}"),
        }
    }

    #[test]
    fn prefix_and_upcast() -> Result<(), CheckpointError> {
        let a = sd().with_prefix("a")?;
        assert_eq!(a.keys().collect::<Vec<_>>(), vec!["x.weight", "y"]);
        assert!(matches!(
            sd().with_prefix("nope"),
            Err(CheckpointError::NotFound { .. })
        ));
        let up = a.upcast_f32()?;
        assert!(up.iter().all(|(_, t)| t.dtype() == DType::F32));
        Ok(())
    }
}
