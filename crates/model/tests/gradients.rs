//! Every parameter of the full model (wrist + proprio enabled) receives a finite, non-zero
//! gradient, through both training engines, and the layer graph's two attention kernels agree.

mod common;

use candle_nn::VarMap;
use model::{count_params, seeded_var_builder, TrainEngine, Vla, VlaConfig};
use std::collections::BTreeMap;

fn grads(cfg: &VlaConfig, engine: TrainEngine) -> (f32, BTreeMap<String, Vec<f32>>) {
    let vm = VarMap::new();
    let model = Vla::new(cfg, seeded_var_builder(&vm, 3)).unwrap();
    assert_eq!(count_params(&vm), cfg.num_params(), "num_params() disagrees with the VarMap");
    let batch = common::random_batch(cfg, 4, 9, 11);
    let (loss, acc) = model.loss_with(engine, &batch, true).unwrap();
    let acc = acc.to_scalar::<f32>().unwrap();
    assert!((0.0..=1.0).contains(&acc));
    let gs = loss.backward().unwrap();
    let data = vm.data().lock().unwrap();
    let mut out = BTreeMap::new();
    for (name, var) in data.iter() {
        let g = gs.get(var.as_tensor()).unwrap_or_else(|| panic!("`{name}` received no gradient"));
        assert_eq!(g.dims(), var.dims(), "{name}");
        out.insert(name.clone(), g.flatten_all().unwrap().to_vec1::<f32>().unwrap());
    }
    (loss.to_scalar::<f32>().unwrap(), out)
}

#[test]
fn every_parameter_gets_a_finite_nonzero_gradient() {
    let cfg = VlaConfig { use_wrist: true, use_proprio: true, ..VlaConfig::tiny() };
    for engine in [TrainEngine::Fused, TrainEngine::Graph] {
        let (loss, gs) = grads(&cfg, engine);
        assert!(loss.is_finite() && loss > 0.0);
        // Near ln(256) at initialisation.
        assert!((loss - (256f32).ln()).abs() < 0.5, "{engine}: initial loss {loss}");
        let mut names = Vec::new();
        for (name, g) in &gs {
            assert!(g.iter().all(|v| v.is_finite()), "{engine}: `{name}` has a non-finite gradient");
            let m = g.iter().fold(0f32, |m, v| m.max(v.abs()));
            assert!(m > 0.0, "{engine}: `{name}` has an all-zero gradient");
            names.push(name.as_str());
        }
        // 2 ViT + 4 LM blocks of 6 tensors; vision 5, projector 4, proprio 2, lm 2, head 1.
        assert_eq!(gs.len(), 6 * 6 + 14, "{engine}: parameters: {names:?}");
    }
}

#[test]
fn every_parameter_gets_a_gradient_with_chunks_wrist_and_proprio() {
    // The experiment preset: 8-action chunks decoded in parallel, wrist camera, proprio token.
    let cfg = VlaConfig::libero128();
    assert!(cfg.chunk == 8 && cfg.use_wrist && cfg.use_proprio && cfg.parallel_decoding);
    let (loss, gs) = grads(&cfg, TrainEngine::Fused);
    assert!((loss - (256f32).ln()).abs() < 0.5, "initial loss {loss}");
    for (name, g) in &gs {
        assert!(g.iter().all(|v| v.is_finite()), "`{name}` has a non-finite gradient");
        assert!(g.iter().any(|v| *v != 0.0), "`{name}` has an all-zero gradient");
    }
    assert_eq!(gs.len(), 6 * 6 + 14);
}

#[test]
fn fused_and_composed_attention_give_the_same_loss_and_gradients() {
    let fused = VlaConfig { use_wrist: true, use_proprio: true, ..VlaConfig::tiny() };
    let composed = VlaConfig { fused_attention: false, ..fused.clone() };
    let (l1, g1) = grads(&fused, TrainEngine::Graph);
    let (l2, g2) = grads(&composed, TrainEngine::Graph);
    assert!((l1 - l2).abs() < 1e-5, "{l1} vs {l2}");
    for (name, a) in &g1 {
        let b = &g2[name];
        let scale = a.iter().fold(1e-6f32, |m, v| m.max(v.abs()));
        let d = a.iter().zip(b).fold(0f32, |m, (x, y)| m.max((x - y).abs()));
        assert!(d <= 1e-3 * scale, "`{name}`: max diff {d} (scale {scale})");
    }
}

#[test]
fn small_preset_parameter_count_matches() {
    let cfg = VlaConfig::small();
    let vm = VarMap::new();
    Vla::new(&cfg, seeded_var_builder(&vm, 1)).unwrap();
    assert_eq!(count_params(&vm), cfg.num_params());
}
