//! The tiny preset memorises 8 synthetic (image, text, action) samples: >= 95% teacher-forced
//! action-token accuracy within 300 AdamW steps (full batch); trained on until the loss is small,
//! greedy KV-cached decoding then reproduces the actions. Exercises AdamW on the custom ops' grads.

mod common;

use candle_nn::{AdamW, Optimizer, ParamsAdamW, VarMap};
use model::{seeded_var_builder, Vla, VlaConfig};

#[test]
fn tiny_model_overfits_eight_samples() {
    // Sets RAYON_NUM_THREADS (see model::threads); this binary runs a single test.
    model::configure_threads(None, Some(1));
    let cfg = VlaConfig::tiny();
    let vm = VarMap::new();
    let model = Vla::new(&cfg, seeded_var_builder(&vm, 0)).unwrap();
    let batch = common::random_batch(&cfg, 8, 12, 1);
    let params = ParamsAdamW { lr: 2e-3, weight_decay: 0.0, ..Default::default() };
    let mut opt = AdamW::new(vm.all_vars(), params).unwrap();
    let mut reached = None;
    let mut first_loss = None;
    let mut last_loss = f32::INFINITY;
    for step in 1..=300 {
        let (loss, acc) = model.loss(&batch, true).unwrap();
        let (l, a) = (loss.to_scalar::<f32>().unwrap(), acc.to_scalar::<f32>().unwrap());
        first_loss.get_or_insert(l);
        last_loss = l;
        if step % 25 == 0 {
            println!("step {step}: loss {l:.4} acc {a:.3}");
        }
        if a >= 0.95 && reached.is_none() {
            reached = Some((step, l));
        }
        if l < 0.02 {
            println!("step {step}: loss {l:.4} acc {a:.3}");
            break;
        }
        model::in_pool(|| opt.backward_step(&loss)).unwrap();
    }
    let (step, loss) = reached.expect("did not reach 95% action-token accuracy in 300 steps");
    println!("reached >= 95% accuracy at step {step} (loss {loss:.4}, initial {:.4})", first_loss.unwrap());
    assert!(last_loss < 0.1 * first_loss.unwrap(), "loss only fell to {last_loss}");
    // Inference agrees with the memorised tokens.
    let pred = model.predict(&batch.images, None, None, &batch.text_ids, &batch.text_len).unwrap();
    let target = batch.action_tokens.to_vec2::<u32>().unwrap();
    let hits: usize =
        pred.iter().zip(&target).map(|(p, t)| p.iter().flatten().zip(t).filter(|(a, b)| a == b).count()).sum();
    assert!(hits as f32 / 56.0 >= 0.95, "greedy decoding matched {hits}/56 tokens");
}
