//! AdamW (decoupled weight decay, Loshchilov & Hutter) as one fused in-place pass over each
//! parameter's f32 buffer: gradient scaling (clipping), both moment updates, bias correction,
//! decay and the parameter write happen in a single loop, instead of the ~12 Candle tensor ops
//! (each allocating a tensor) of a composed AdamW. Weight decay applies to matrices only (rank
//! >= 2), not to norms, biases or other 1-D gains — the trainer's rule.

use crate::ops::simd::{dot, simd_kernel};
use crate::ops::with_f32;
use candle_core::backprop::GradStore;
use candle_core::{bail, CpuStorage, InplaceOp2, Layout, Result, Tensor, Var};
use rayon::prelude::*;
use std::cell::RefCell;

/// AdamW hyper-parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdamWConfig {
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    pub weight_decay: f64,
}

impl Default for AdamWConfig {
    /// PyTorch's defaults: betas (0.9, 0.999), eps 1e-8, weight decay 0.01.
    fn default() -> Self {
        Self { beta1: 0.9, beta2: 0.999, eps: 1e-8, weight_decay: 0.01 }
    }
}

/// Per-step constants of the update.
#[derive(Debug, Clone, Copy)]
struct StepConsts {
    b1: f32,
    b2: f32,
    /// lr / (1 - beta1^t)
    step: f32,
    /// 1 / sqrt(1 - beta2^t)
    inv_sqrt_bc2: f32,
    eps: f32,
    /// 1 - lr * weight_decay (1 for vectors)
    decay: f32,
    grad_scale: f32,
}

simd_kernel! {
    fn adamw_kernel(theta: &mut [f32], m: &mut [f32], v: &mut [f32], g: &[f32], c: StepConsts) {
        let n = theta.len().min(m.len()).min(v.len()).min(g.len());
        let (theta, m, v, g) = (&mut theta[..n], &mut m[..n], &mut v[..n], &g[..n]);
        for i in 0..n {
            let gi = g[i] * c.grad_scale;
            let mi = c.b1 * m[i] + (1.0 - c.b1) * gi;
            let vi = c.b2 * v[i] + (1.0 - c.b2) * gi * gi;
            m[i] = mi;
            v[i] = vi;
            theta[i] = theta[i] * c.decay - c.step * mi / (vi.sqrt() * c.inv_sqrt_bc2 + c.eps);
        }
    }
}

/// The in-place update of one parameter (its storage is the op's destination).
struct UpdateOp<'a> {
    m: RefCell<&'a mut [f32]>,
    v: RefCell<&'a mut [f32]>,
    consts: StepConsts,
}

impl InplaceOp2 for UpdateOp<'_> {
    fn name(&self) -> &'static str {
        "adamw-update"
    }

    fn cpu_fwd(&self, s1: &mut CpuStorage, l1: &Layout, s2: &CpuStorage, l2: &Layout) -> Result<()> {
        let (CpuStorage::F32(theta), CpuStorage::F32(g)) = (s1, s2) else {
            bail!("adamw: parameters and gradients must be f32");
        };
        let (Some((a1, b1)), Some((a2, b2))) = (l1.contiguous_offsets(), l2.contiguous_offsets()) else {
            bail!("adamw: parameter and gradient must be contiguous");
        };
        let (theta, g) = (&mut theta[a1..b1], &g[a2..b2]);
        let (mut m, mut v) = (self.m.borrow_mut(), self.v.borrow_mut());
        if theta.len() != g.len() || m.len() != g.len() || v.len() != g.len() {
            bail!("adamw: parameter {} / gradient {} / moments {} sizes differ", theta.len(), g.len(), m.len());
        }
        const CHUNK: usize = 1 << 15;
        let c = self.consts;
        theta
            .par_chunks_mut(CHUNK)
            .zip(m.par_chunks_mut(CHUNK))
            .zip(v.par_chunks_mut(CHUNK))
            .zip(g.par_chunks(CHUNK))
            .for_each(|(((t, m), v), g)| adamw_kernel(t, m, v, g, c));
        Ok(())
    }
}

/// Sum of squares of a tensor's elements (f64 accumulation across rows).
pub fn sum_squares(t: &Tensor) -> Result<f64> {
    with_f32(t, "sum-squares", |xs| Ok(xs.par_chunks(1 << 15).map(|c| dot(c, c) as f64).sum()))
}

/// AdamW over a list of variables with its moments as plain f32 buffers.
pub struct AdamW {
    vars: Vec<Var>,
    m: Vec<Vec<f32>>,
    v: Vec<Vec<f32>>,
    /// Steps taken (bias correction).
    pub t: u64,
    cfg: AdamWConfig,
}

impl AdamW {
    /// Zero moments for every variable (f32 variables only).
    pub fn new(vars: Vec<Var>, cfg: AdamWConfig) -> Result<Self> {
        if let Some(v) = vars.iter().find(|v| v.dtype() != candle_core::DType::F32) {
            bail!("adamw: variables must be f32, got {:?}", v.dtype());
        }
        let m: Vec<Vec<f32>> = vars.iter().map(|v| vec![0f32; v.elem_count()]).collect();
        let v = m.clone();
        Ok(Self { vars, m, v, t: 0, cfg })
    }

    pub fn vars(&self) -> &[Var] {
        &self.vars
    }

    pub fn config(&self) -> AdamWConfig {
        self.cfg
    }

    /// First and second moments of variable `i`.
    pub fn moments(&self, i: usize) -> (&[f32], &[f32]) {
        (&self.m[i], &self.v[i])
    }

    /// Replaces the moments of variable `i` (sizes must match the variable).
    pub fn set_moments(&mut self, i: usize, m: Vec<f32>, v: Vec<f32>) -> Result<()> {
        let n = match self.vars.get(i) {
            Some(var) => var.elem_count(),
            None => bail!("adamw: no variable {i}"),
        };
        if m.len() != n || v.len() != n {
            bail!("adamw: moments of sizes {} / {} for a variable of {n} elements", m.len(), v.len());
        }
        self.m[i] = m;
        self.v[i] = v;
        Ok(())
    }

    /// Global L2 norm of the gradients of our variables.
    pub fn grad_norm(&self, grads: &GradStore) -> Result<f64> {
        let mut total = 0f64;
        for var in &self.vars {
            if let Some(g) = grads.get(var.as_tensor()) {
                total += sum_squares(g)?;
            }
        }
        Ok(total.sqrt())
    }

    /// One update with learning rate `lr`, gradients multiplied by `grad_scale` (clipping) first.
    /// Variables without a gradient are left alone (their moments too).
    pub fn step(&mut self, grads: &GradStore, lr: f64, grad_scale: f64) -> Result<()> {
        self.t += 1;
        let c = self.cfg;
        let bc1 = 1.0 - c.beta1.powi(self.t as i32);
        let bc2 = 1.0 - c.beta2.powi(self.t as i32);
        for ((var, m), v) in self.vars.iter().zip(&mut self.m).zip(&mut self.v) {
            let Some(g) = grads.get(var.as_tensor()) else { continue };
            if g.dims() != var.dims() {
                bail!("adamw: gradient {:?} for a variable {:?}", g.dims(), var.dims());
            }
            let decay = if var.rank() >= 2 { 1.0 - lr * c.weight_decay } else { 1.0 };
            let consts = StepConsts {
                b1: c.beta1 as f32,
                b2: c.beta2 as f32,
                step: (lr / bc1) as f32,
                inv_sqrt_bc2: (1.0 / bc2.sqrt()) as f32,
                eps: c.eps as f32,
                decay: decay as f32,
                grad_scale: grad_scale as f32,
            };
            let g = g.contiguous()?;
            let op = UpdateOp { m: RefCell::new(m), v: RefCell::new(v), consts };
            var.as_tensor().inplace_op2(&g, &op)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    /// Step `t` of the reference at learning rate `lr`; `decay`: the variable is a matrix.
    #[derive(Clone, Copy)]
    struct RefStep {
        t: i32,
        lr: f64,
        c: AdamWConfig,
        decay: bool,
    }

    /// The composed-tensor AdamW this replaces, for one step on one variable.
    fn reference(theta: &[f32], g: &[f32], m: &[f32], v: &[f32], s: RefStep) -> Vec<f32> {
        let RefStep { t, lr, c, decay: rank2 } = s;
        let (b1, b2) = (c.beta1, c.beta2);
        theta
            .iter()
            .zip(g)
            .zip(m.iter().zip(v))
            .map(|((&th, &g), (&m, &v))| {
                let (th, g, m, v) = (th as f64, g as f64, m as f64, v as f64);
                let m = b1 * m + (1.0 - b1) * g;
                let v = b2 * v + (1.0 - b2) * g * g;
                let upd = (m / (1.0 - b1.powi(t))) / ((v / (1.0 - b2.powi(t))).sqrt() + c.eps);
                let decayed = if rank2 { th * (1.0 - lr * c.weight_decay) } else { th };
                (decayed - lr * upd) as f32
            })
            .collect()
    }

    #[test]
    fn fused_update_matches_the_formula_and_decays_matrices_only() {
        let dev = Device::Cpu;
        let w = Var::from_vec(vec![0.5f32, -1.0, 2.0, 0.1], (2, 2), &dev).unwrap();
        let b = Var::from_vec(vec![0.3f32, -0.2], 2, &dev).unwrap();
        let cfg = AdamWConfig { weight_decay: 0.1, ..Default::default() };
        let mut opt = AdamW::new(vec![w.clone(), b.clone()], cfg).unwrap();
        let (mut tw, mut tb) = (w.as_tensor().flatten_all().unwrap().to_vec1::<f32>().unwrap(), vec![0.3f32, -0.2]);
        let (mut mw, mut vw, mut mb, mut vb) = (vec![0f32; 4], vec![0f32; 4], vec![0f32; 2], vec![0f32; 2]);
        for step in 1..=3 {
            let loss = ((w.as_tensor().sqr().unwrap().sum_all().unwrap() * 0.5).unwrap()
                + (b.as_tensor() * 3.0).unwrap().sum_all().unwrap())
            .unwrap();
            let grads = loss.backward().unwrap();
            let gw = grads.get(w.as_tensor()).unwrap().flatten_all().unwrap().to_vec1::<f32>().unwrap();
            let gb = grads.get(b.as_tensor()).unwrap().to_vec1::<f32>().unwrap();
            let norm = opt.grad_norm(&grads).unwrap();
            let expect = (gw.iter().chain(&gb).map(|x| (x * x) as f64).sum::<f64>()).sqrt();
            assert!((norm - expect).abs() < 1e-6);
            let scale = 0.5;
            let gws: Vec<f32> = gw.iter().map(|x| x * scale).collect();
            let gbs: Vec<f32> = gb.iter().map(|x| x * scale).collect();
            tw = reference(&tw, &gws, &mw, &vw, RefStep { t: step, lr: 0.01, c: cfg, decay: true });
            tb = reference(&tb, &gbs, &mb, &vb, RefStep { t: step, lr: 0.01, c: cfg, decay: false });
            for (mm, vv, gg) in [(&mut mw, &mut vw, &gws), (&mut mb, &mut vb, &gbs)] {
                for i in 0..gg.len() {
                    mm[i] = 0.9 * mm[i] + 0.1 * gg[i];
                    vv[i] = 0.999 * vv[i] + 0.001 * gg[i] * gg[i];
                }
            }
            opt.step(&grads, 0.01, scale as f64).unwrap();
            let got_w = w.as_tensor().flatten_all().unwrap().to_vec1::<f32>().unwrap();
            let got_b = b.as_tensor().to_vec1::<f32>().unwrap();
            assert!(got_w.iter().zip(&tw).all(|(a, e)| (a - e).abs() < 1e-6), "{got_w:?} vs {tw:?}");
            assert!(got_b.iter().zip(&tb).all(|(a, e)| (a - e).abs() < 1e-6), "{got_b:?} vs {tb:?}");
        }
        assert_eq!(opt.t, 3);
        assert!(opt.moments(0).0.iter().zip(&mw).all(|(a, e)| (a - e).abs() < 1e-6));
        assert!(opt.set_moments(1, vec![0.0; 3], vec![0.0; 2]).is_err());
    }
}
