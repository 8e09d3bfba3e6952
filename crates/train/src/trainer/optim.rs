//! AdamW (decoupled weight decay) with global-norm gradient clipping, whose moment buffers can
//! be saved and restored — candle-nn's `AdamW` keeps them private, and an exactly resumable run
//! needs them. Weight decay applies to matrices only (not to norms, biases or 1-D gains).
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
    vars: Vec<(String, Var)>,
    m: Vec<Tensor>,
    v: Vec<Tensor>,
    /// Optimizer steps taken (bias correction).
    pub t: u64,
    p: AdamWParams,
}

impl AdamW {
    /// `vars` sorted by name so that the update order (and the file) is deterministic.
    pub fn new(mut vars: Vec<(String, Var)>, p: AdamWParams) -> Result<Self> {
        vars.sort_by(|a, b| a.0.cmp(&b.0));
        let m = vars.iter().map(|(_, v)| v.as_tensor().zeros_like()).collect::<candle_core::Result<Vec<_>>>()?;
        let v = m.clone();
        Ok(Self { vars, m, v, t: 0, p })
    }

    /// Global L2 norm of the gradients of our variables.
    pub fn grad_norm(&self, grads: &GradStore) -> Result<f64> {
        let mut total = 0f64;
        for (_, var) in &self.vars {
            if let Some(g) = grads.get(var.as_tensor()) {
                total += f64::from(g.sqr()?.sum_all()?.to_scalar::<f32>()?);
            }
        }
        Ok(total.sqrt())
    }

    /// One update with learning rate `lr`; gradients are scaled by `scale` (clipping) first.
    pub fn step(&mut self, grads: &GradStore, lr: f64, scale: f64) -> Result<()> {
        self.t += 1;
        let (b1, b2) = (self.p.beta1, self.p.beta2);
        let bc1 = 1.0 - b1.powi(self.t as i32);
        let bc2 = 1.0 - b2.powi(self.t as i32);
        for (i, (name, var)) in self.vars.iter().enumerate() {
            let Some(g) = grads.get(var.as_tensor()) else { continue };
            let g = if scale != 1.0 { (g * scale)? } else { g.clone() };
            let m = ((&self.m[i] * b1)? + (&g * (1.0 - b1))?)?;
            let v = ((&self.v[i] * b2)? + (g.sqr()? * (1.0 - b2))?)?;
            let update = ((&m / bc1)? / ((&v / bc2)?.sqrt()? + self.p.eps)?)?;
            let theta = var.as_tensor();
            let decayed = if theta.rank() >= 2 && self.p.weight_decay > 0.0 { (theta * (1.0 - lr * self.p.weight_decay))? } else { theta.clone() };
            let next = (decayed - (update * lr)?)?;
            var.set(&next).with_context(|| format!("updating {name}"))?;
            self.m[i] = m;
            self.v[i] = v;
        }
        Ok(())
    }

    /// Saves the moments as `m.<name>` / `v.<name>` (via a temporary file and a rename).
    pub fn save(&self, path: &Path) -> Result<()> {
        let mut map: HashMap<String, Tensor> = HashMap::new();
        for (i, (name, _)) in self.vars.iter().enumerate() {
            map.insert(format!("m.{name}"), self.m[i].clone());
            map.insert(format!("v.{name}"), self.v[i].clone());
        }
        let tmp = path.with_extension("safetensors.tmp");
        candle_core::safetensors::save(&map, &tmp).with_context(|| format!("writing {}", tmp.display()))?;
        std::fs::rename(&tmp, path).with_context(|| format!("renaming {}", tmp.display()))?;
        Ok(())
    }

    /// Restores moments written by [`AdamW::save`]; every variable must be present with its shape.
    pub fn load(&mut self, path: &Path, t: u64) -> Result<()> {
        let map = candle_core::safetensors::load(path, &candle_core::Device::Cpu).with_context(|| format!("reading {}", path.display()))?;
        for (i, (name, var)) in self.vars.iter().enumerate() {
            for (buf, key) in [(&mut self.m[i], format!("m.{name}")), (&mut self.v[i], format!("v.{name}"))] {
                let t = map.get(&key).with_context(|| format!("{}: missing optimizer tensor {key}", path.display()))?;
                anyhow::ensure!(t.dims() == var.dims(), "{}: {key} has shape {:?}, the model's {name} has {:?}", path.display(), t.dims(), var.dims());
                *buf = t.clone();
            }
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
        assert_eq!(o2.m[0].to_vec1::<f32>().unwrap(), opt.m[0].to_vec1::<f32>().unwrap());
        let y = Var::from_slice(&[1.0f32, 2.0, 3.0], 3, &Device::Cpu).unwrap();
        let mut o3 = AdamW::new(vec![("x".into(), y)], p).unwrap();
        assert!(o3.load(&f, 1).unwrap_err().to_string().contains("shape"));
    }
}
