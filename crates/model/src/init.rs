//! Reproducible parameter initialisation. Candle's CPU random generator cannot be seeded
//! (`Device::set_seed` fails on CPU), so `seeded_var_builder` wraps a `VarMap` in a VarBuilder
//! backend that draws the `Init` hints of every new variable from a ChaCha8 stream: the same seed
//! and config give bit-identical weights. Variables already in the VarMap are returned as they are.

use candle_core::{bail, DType, Device, Result, Shape, Tensor, Var};
use candle_nn::var_builder::SimpleBackend;
use candle_nn::{Init, VarBuilder, VarMap};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use std::sync::Mutex;

struct SeededVarMap {
    varmap: VarMap,
    rng: Mutex<ChaCha8Rng>,
}

/// Standard normal samples by Box-Muller.
fn normals(rng: &mut ChaCha8Rng, n: usize, mean: f64, std: f64) -> Vec<f32> {
    let mut out = Vec::with_capacity(n + 1);
    while out.len() < n {
        let u1: f64 = 1.0 - rng.random::<f64>(); // (0, 1]
        let u2: f64 = rng.random::<f64>();
        let r = (-2.0 * u1.ln()).sqrt();
        let a = std::f64::consts::TAU * u2;
        out.push((mean + std * r * a.cos()) as f32);
        out.push((mean + std * r * a.sin()) as f32);
    }
    out.truncate(n);
    out
}

impl SimpleBackend for SeededVarMap {
    fn get(&self, s: Shape, name: &str, h: Init, dtype: DType, dev: &Device) -> Result<Tensor> {
        let mut data = match self.varmap.data().lock() {
            Ok(d) => d,
            Err(_) => bail!("var map lock poisoned while creating `{name}`"),
        };
        if let Some(v) = data.get(name) {
            if v.shape() != &s {
                bail!("shape mismatch on {name}: requested {s:?}, existing {:?}", v.shape());
            }
            return Ok(v.as_tensor().clone());
        }
        let n = s.elem_count();
        let values = {
            let mut rng = match self.rng.lock() {
                Ok(r) => r,
                Err(_) => bail!("rng lock poisoned while creating `{name}`"),
            };
            match h {
                Init::Const(c) => vec![c as f32; n],
                Init::Randn { mean, stdev } => normals(&mut rng, n, mean, stdev),
                Init::Uniform { lo, up } => (0..n).map(|_| (lo + (up - lo) * rng.random::<f64>()) as f32).collect(),
                other => bail!("seeded init of `{name}`: unsupported hint {other:?}"),
            }
        };
        let var = Var::from_tensor(&Tensor::from_vec(values, s, dev)?.to_dtype(dtype)?)?;
        let t = var.as_tensor().clone();
        data.insert(name.to_string(), var);
        Ok(t)
    }

    fn get_unchecked(&self, name: &str, _dtype: DType, _dev: &Device) -> Result<Tensor> {
        bail!("seeded var builder: `{name}` must be requested with a shape")
    }

    fn contains_tensor(&self, name: &str) -> bool {
        self.varmap.data().lock().map(|d| d.contains_key(name)).unwrap_or(false)
    }
}

/// A VarBuilder (f32, CPU) that creates variables in `varmap` from a seeded random stream.
pub fn seeded_var_builder(varmap: &VarMap, seed: u64) -> VarBuilder<'static> {
    let backend = SeededVarMap { varmap: varmap.clone(), rng: Mutex::new(ChaCha8Rng::seed_from_u64(seed)) };
    VarBuilder::from_backend(Box::new(backend), DType::F32, Device::Cpu)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_seed_same_weights_and_normal_statistics() {
        let (a, b, c) = (VarMap::new(), VarMap::new(), VarMap::new());
        let init = Init::Randn { mean: 0.0, stdev: 0.5 };
        let ta = seeded_var_builder(&a, 7).get_with_hints((100, 50), "w", init).unwrap();
        let tb = seeded_var_builder(&b, 7).get_with_hints((100, 50), "w", init).unwrap();
        let tc = seeded_var_builder(&c, 8).get_with_hints((100, 50), "w", init).unwrap();
        let (va, vb, vc) = (
            ta.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
            tb.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
            tc.flatten_all().unwrap().to_vec1::<f32>().unwrap(),
        );
        assert_eq!(va, vb);
        assert_ne!(va, vc);
        let mean = va.iter().sum::<f32>() / va.len() as f32;
        let var = va.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / va.len() as f32;
        assert!(mean.abs() < 0.03, "mean {mean}");
        assert!((var.sqrt() - 0.5).abs() < 0.03, "std {}", var.sqrt());
        assert_eq!(a.all_vars().len(), 1);
    }

    #[test]
    fn existing_variables_are_reused_and_shapes_checked() {
        let vm = VarMap::new();
        let vb = seeded_var_builder(&vm, 1);
        let t1 = vb.get_with_hints(4, "x", Init::Const(2.0)).unwrap();
        let t2 = vb.get_with_hints(4, "x", Init::Const(3.0)).unwrap();
        assert_eq!(t2.to_vec1::<f32>().unwrap(), vec![2.0; 4]);
        assert_eq!(t1.id(), t2.id());
        assert!(vb.get_with_hints(5, "x", Init::Const(0.0)).is_err());
    }
}
