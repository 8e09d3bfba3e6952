//! The engine against the Candle layer graph (loss, accuracy and every gradient), its dropout
//! gradient against finite differences, and the lazy-backward path.

use super::*;
use crate::{seeded_var_builder, PROPRIO_DIM};
use candle_nn::VarMap;
use rand::{Rng, SeedableRng};

fn batch(cfg: &VlaConfig, b: usize, max_len: usize, seed: u64) -> Batch {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let dev = Device::Cpu;
    let s = cfg.image_size;
    let mut img = || {
        let v: Vec<f32> = (0..b * 3 * s * s).map(|_| rng.random::<f32>()).collect();
        Tensor::from_vec(v, (b, 3, s, s), &dev).unwrap()
    };
    let images = img();
    let wrist = cfg.use_wrist.then(img);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed + 1);
    let proprio = cfg.use_proprio.then(|| {
        let v: Vec<f32> = (0..b * PROPRIO_DIM).map(|_| rng.random::<f32>() - 0.5).collect();
        Tensor::from_vec(v, (b, PROPRIO_DIM), &dev).unwrap()
    });
    let text_len: Vec<usize> = (0..b).map(|_| rng.random_range(1..=max_len)).collect();
    let mut ids = vec![0u32; b * max_len];
    for (i, &l) in text_len.iter().enumerate() {
        for j in 0..l {
            ids[i * max_len + j] = rng.random_range(2..cfg.text_vocab_size as u32);
        }
    }
    let n_act = cfg.action_tokens();
    let acts: Vec<u32> = (0..b * n_act).map(|_| rng.random_range(0..256)).collect();
    Batch {
        images,
        wrist,
        proprio,
        text_ids: Tensor::from_vec(ids, (b, max_len), &dev).unwrap(),
        text_len,
        action_tokens: Tensor::from_vec(acts, (b, n_act), &dev).unwrap(),
    }
}

fn grads_of(vm: &VarMap, loss: &Tensor) -> Vec<(String, Vec<f32>)> {
    let gs = loss.backward().unwrap();
    let data = vm.data().lock().unwrap();
    let mut out: Vec<_> = data
        .iter()
        .map(|(k, v)| {
            let g = gs.get(v.as_tensor()).unwrap_or_else(|| panic!("`{k}` received no gradient"));
            (k.clone(), g.flatten_all().unwrap().to_vec1::<f32>().unwrap())
        })
        .collect();
    out.sort_by(|a, b| a.0.cmp(&b.0));
    out
}

fn assert_close(a: &[(String, Vec<f32>)], b: &[(String, Vec<f32>)], tol: f32) {
    assert_eq!(a.len(), b.len());
    for ((name, x), (_, y)) in a.iter().zip(b) {
        let scale = x.iter().fold(1e-6f32, |m, v| m.max(v.abs()));
        let d = x.iter().zip(y).fold(0f32, |m, (p, q)| m.max((p - q).abs()));
        assert!(d <= tol * scale, "`{name}`: max diff {d} (scale {scale})");
    }
}

fn engine_matches_layers(cfg: &VlaConfig, b: usize) {
    let vm = VarMap::new();
    let vla = Vla::new(cfg, seeded_var_builder(&vm, 4)).unwrap();
    let bt = batch(cfg, b, 9, 17);
    let (l1, a1) = vla.loss(&bt, true).unwrap();
    let (l2, a2) = vla.loss_layers(&bt, true).unwrap();
    let (l1v, l2v) = (l1.to_scalar::<f32>().unwrap(), l2.to_scalar::<f32>().unwrap());
    assert!((l1v - l2v).abs() < 1e-5, "loss {l1v} vs {l2v}");
    assert_eq!(a1.to_scalar::<f32>().unwrap(), a2.to_scalar::<f32>().unwrap());
    assert_close(&grads_of(&vm, &l1), &grads_of(&vm, &l2), 1e-3);
}

#[test]
fn engine_matches_the_layer_graph() {
    engine_matches_layers(&VlaConfig::tiny(), 11);
}

#[test]
fn engine_matches_the_layer_graph_with_wrist_and_proprio() {
    let cfg = VlaConfig { use_wrist: true, use_proprio: true, ..VlaConfig::tiny() };
    engine_matches_layers(&cfg, 5);
}

#[test]
fn engine_matches_the_layer_graph_for_every_preset_and_one_layer() {
    // Every preset a config can name (the paper configs use `libero128`), at its own layer count
    // and with one LM layer (where the tail block is the only one). Dropout is off here because
    // the two paths draw different masks; its gradient has its own test below.
    for name in VlaConfig::PRESETS {
        let base = VlaConfig { dropout: 0.0, ..VlaConfig::preset(name).unwrap() };
        engine_matches_layers(&base, 3);
        engine_matches_layers(&VlaConfig { layers: 1, ..base }, 2);
    }
}

#[test]
fn engine_matches_the_layer_graph_with_autoregressive_chunks() {
    let cfg = VlaConfig { chunk: 2, use_proprio: true, ..VlaConfig::tiny() };
    engine_matches_layers(&cfg, 4);
    let par = VlaConfig { chunk: 3, parallel_decoding: true, use_wrist: true, ..VlaConfig::tiny() };
    engine_matches_layers(&par, 4);
}

#[test]
fn losses_and_gradients_do_not_depend_on_the_thread_count() {
    let cfg = VlaConfig { dropout: 0.1, ..VlaConfig::libero128() };
    let vm = VarMap::new();
    let vla = Vla::new(&cfg, seeded_var_builder(&vm, 12)).unwrap();
    let bt = batch(&cfg, 12, 7, 4);
    let with_threads = |n: usize| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(n).build().unwrap();
        pool.install(|| {
            let (l, a) = loss(&vla, &bt, true, Some(99)).unwrap();
            (l.to_scalar::<f32>().unwrap(), a.to_scalar::<f32>().unwrap(), grads_of(&vm, &l))
        })
    };
    let one = with_threads(1);
    assert_eq!(with_threads(2), one, "2 threads changed the loss, accuracy or a gradient");
    assert_eq!(with_threads(3), one, "3 threads changed the loss, accuracy or a gradient");
}

#[test]
fn backward_scales_and_recomputes_when_not_trained_eagerly() {
    let cfg = VlaConfig::tiny();
    let vm = VarMap::new();
    let vla = Vla::new(&cfg, seeded_var_builder(&vm, 2)).unwrap();
    let bt = batch(&cfg, 3, 6, 5);
    let (eager, _) = loss(&vla, &bt, true, None).unwrap();
    let (lazy, _) = loss(&vla, &bt, false, None).unwrap();
    let g1 = grads_of(&vm, &(eager * 3.0).unwrap());
    let g2: Vec<_> = grads_of(&vm, &lazy).into_iter().map(|(k, g)| (k, g.iter().map(|v| v * 3.0).collect())).collect();
    assert_close(&g1, &g2, 1e-6);
}

#[test]
fn dropout_gradient_matches_finite_differences() {
    let cfg = VlaConfig { dropout: 0.2, use_proprio: true, layers: 2, ..VlaConfig::tiny() };
    let vm = VarMap::new();
    let vla = Vla::new(&cfg, seeded_var_builder(&vm, 8)).unwrap();
    let bt = batch(&cfg, 3, 5, 9);
    let eval = |seed| loss(&vla, &bt, true, Some(seed)).unwrap().0;
    let l0 = eval(7);
    assert_eq!(l0.to_scalar::<f32>().unwrap(), eval(7).to_scalar::<f32>().unwrap(), "same seed, same masks");
    assert_ne!(l0.to_scalar::<f32>().unwrap(), eval(8).to_scalar::<f32>().unwrap(), "masks change with the seed");
    let no_drop = loss(&vla, &bt, false, Some(7)).unwrap().0.to_scalar::<f32>().unwrap();
    assert_ne!(l0.to_scalar::<f32>().unwrap(), no_drop);
    // Directional derivative along the backprop gradient itself, d = g / |g|: the central
    // difference (L(p + e d) - L(p - e d)) / 2e must equal |g|. The earlier check along an
    // unnormalised random direction (entries in [-0.5, 0.5], e = 1e-3) took a step of norm ~0.1
    // for a derivative of ~0.06, small beside |g| ~ 6.6: it passed here and missed by 6% on
    // CI's machine. Along the gradient the derivative is the largest there is.
    let gs = l0.backward().unwrap();
    let vars = vm.all_vars();
    let grads: Vec<Tensor> = vars.iter().map(|v| gs.get(v.as_tensor()).unwrap().copy().unwrap()).collect();
    let norm = grads
        .iter()
        .map(|g| g.sqr().unwrap().sum_all().unwrap().to_scalar::<f32>().unwrap() as f64)
        .sum::<f64>()
        .sqrt();
    assert!(norm > 1e-3, "gradient norm {norm}");
    let originals: Vec<Tensor> = vars.iter().map(|v| v.as_tensor().copy().unwrap()).collect();
    let at = |step: f64| {
        for ((v, o), g) in vars.iter().zip(&originals).zip(&grads) {
            v.set(&(o + (g * (step / norm)).unwrap()).unwrap()).unwrap();
        }
        eval(7).to_scalar::<f32>().unwrap() as f64
    };
    // The error of a central difference shrinks as e^2 (measured here: 7.6e-2, 9.4e-3, 8.7e-4 of
    // |g| at e = 3e-2, 1e-2, 3e-3), which a wrong gradient would not do.
    let rel = |eps: f64| ((at(eps) - at(-eps)) / (2.0 * eps) - norm).abs() / norm;
    let (coarse, fine) = (rel(1e-2), rel(3e-3));
    assert!(fine <= 5e-3, "finite difference off by {fine:.2e} of backprop |g| = {norm} at e = 3e-3");
    assert!(
        fine < coarse / 3.0,
        "finite-difference error did not shrink with e: {coarse:.2e} at 1e-2, {fine:.2e} at 3e-3"
    );
}

#[test]
fn micro_batches_cover_the_batch_with_bounded_size() {
    assert_eq!(micro_batch_size(32), 8);
    assert_eq!(micro_batch_size(1), 1);
    assert_eq!(micro_batch_size(256), 8);
    assert_eq!(micro_batch_size(5), 2);
    assert_eq!(micro_batch_size(12), 3);
    assert_eq!(micro_batch_size(66), 8);
    assert_eq!(micro_batch_size(2), 1);
}

#[test]
fn results_are_bit_for_bit_reproducible() {
    let cfg = VlaConfig::tiny();
    let vm = VarMap::new();
    let vla = Vla::new(&cfg, seeded_var_builder(&vm, 6)).unwrap();
    let bt = batch(&cfg, 13, 8, 3);
    let run = || {
        let (l, _) = vla.loss(&bt, true).unwrap();
        (l.to_scalar::<f32>().unwrap(), grads_of(&vm, &l))
    };
    let first = run();
    for _ in 0..3 {
        assert_eq!(run(), first, "the loss or a gradient changed between identical calls");
    }
}
