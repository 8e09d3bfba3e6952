//! AdamW (decoupled weight decay) with global-norm gradient clipping, whose moment buffers can
//! be saved and restored — an exactly resumable run needs them. Weight decay applies to matrices
//! only (not to norms, biases or 1-D gains). The update itself is `model::AdamW`: one fused
//! in-place pass per parameter over raw f32 buffers (no temporary tensors); this type adds the
//! variable names (sorted, so the update order and the file are deterministic) and the file format.
use anyhow::{Context, Result};
use candle_core::backprop::GradStore;
use candle_core::{Tensor, Var};
use std::collections::HashMap;
use std::path::Path;

#[derive(Debug, Clone, Copy)]
pub struct AdamWParams {
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    pub weight_decay: f64,
}

pub struct AdamW {
    names: Vec<String>,
    inner: model::AdamW,
    /// Optimizer steps taken (bias correction).
    pub t: u64,
}

impl AdamW {
    /// `vars` sorted by name so that the update order (and the file) is deterministic.
    pub fn new(mut vars: Vec<(String, Var)>, p: AdamWParams) -> Result<Self> {
        vars.sort_by(|a, b| a.0.cmp(&b.0));
        let (names, vars): (Vec<String>, Vec<Var>) = vars.into_iter().unzip();
        let cfg = model::AdamWConfig { beta1: p.beta1, beta2: p.beta2, eps: p.eps, weight_decay: p.weight_decay };
        Ok(Self { names, inner: model::AdamW::new(vars, cfg)?, t: 0 })
    }

    /// Global L2 norm of the gradients of our variables.
    pub fn grad_norm(&self, grads: &GradStore) -> Result<f64> {
        Ok(self.inner.grad_norm(grads)?)
    }

    /// One update with learning rate `lr`; gradients are scaled by `scale` (clipping) first.
    pub fn step(&mut self, grads: &GradStore, lr: f64, scale: f64) -> Result<()> {
        self.inner.t = self.t;
        self.inner.step(grads, lr, scale)?;
        self.t = self.inner.t;
        Ok(())
    }

    /// Saves the moments as `m.<name>` / `v.<name>` (via a temporary file and a rename).
    pub fn save(&self, path: &Path) -> Result<()> {
        let mut map: HashMap<String, Tensor> = HashMap::new();
        for (i, (name, var)) in self.names.iter().zip(self.inner.vars()).enumerate() {
            let (m, v) = self.inner.moments(i);
            map.insert(format!("m.{name}"), Tensor::from_slice(m, var.shape(), var.device())?);
            map.insert(format!("v.{name}"), Tensor::from_slice(v, var.shape(), var.device())?);
        }
        let tmp = path.with_extension("safetensors.tmp");
        candle_core::safetensors::save(&map, &tmp).with_context(|| format!("writing {}", tmp.display()))?;
        std::fs::rename(&tmp, path).with_context(|| format!("renaming {}", tmp.display()))?;
        Ok(())
    }

    /// Restores moments written by [`AdamW::save`]; every variable must be present with its shape.
    pub fn load(&mut self, path: &Path, t: u64) -> Result<()> {
        let map = candle_core::safetensors::load(path, &candle_core::Device::Cpu)
            .with_context(|| format!("reading {}", path.display()))?;
        let mut loaded = Vec::with_capacity(self.names.len());
        for (name, var) in self.names.iter().zip(self.inner.vars()) {
            let mut pair = Vec::with_capacity(2);
            for key in [format!("m.{name}"), format!("v.{name}")] {
                let t = map.get(&key).with_context(|| format!("{}: missing optimizer tensor {key}", path.display()))?;
                anyhow::ensure!(
                    t.dims() == var.dims(),
                    "{}: {key} has shape {:?}, the model's {name} has {:?}",
                    path.display(),
                    t.dims(),
                    var.dims()
                );
                pair.push(t.to_dtype(candle_core::DType::F32)?.flatten_all()?.to_vec1::<f32>()?);
            }
            loaded.push(pair);
        }
        for (i, mut pair) in loaded.into_iter().enumerate() {
            let v = pair.pop().unwrap_or_default();
            let m = pair.pop().unwrap_or_default();
            self.inner.set_moments(i, m, v)?;
        }
        self.t = t;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::{Device, Var};

    #[test]
    fn adamw_minimises_a_quadratic_and_round_trips() {
        let x = Var::from_slice(&[3.0f32, -2.0], 2, &Device::Cpu).unwrap();
        let p = AdamWParams { beta1: 0.9, beta2: 0.999, eps: 1e-8, weight_decay: 0.0 };
        let mut opt = AdamW::new(vec![("x".into(), x.clone())], p).unwrap();
        for _ in 0..500 {
            let loss = x.as_tensor().sqr().unwrap().sum_all().unwrap();
            let g = loss.backward().unwrap();
            opt.step(&g, 0.05, 1.0).unwrap();
        }
        let v = x.as_tensor().to_vec1::<f32>().unwrap();
        assert!(v.iter().all(|a| a.abs() < 0.05), "{v:?}");
        let d = tempfile::tempdir().unwrap();
        let f = d.path().join("opt.safetensors");
        opt.save(&f).unwrap();
        let mut o2 = AdamW::new(vec![("x".into(), x.clone())], p).unwrap();
        o2.load(&f, opt.t).unwrap();
        assert_eq!(o2.inner.moments(0), opt.inner.moments(0));
        assert_eq!(o2.t, opt.t);
        let y = Var::from_slice(&[1.0f32, 2.0, 3.0], 3, &Device::Cpu).unwrap();
        let mut o3 = AdamW::new(vec![("x".into(), y)], p).unwrap();
        assert!(o3.load(&f, 1).unwrap_err().to_string().contains("shape"));
    }
}
