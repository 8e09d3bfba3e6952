//! Greedy decoding with the KV cache returns exactly the tokens (and, to float tolerance, the
//! logits) of full recomputation with the teacher-forced forward pass, for single actions and
//! autoregressive chunks; parallel decoding returns the argmax of the training forward pass;
//! results do not depend on text padding or on which other samples share the batch.

mod common;

use candle_nn::VarMap;
use model::ops::cross_entropy::argmax;
use model::{seeded_var_builder, Batch, Vla, VlaConfig};

fn model(cfg: &VlaConfig) -> Vla {
    let vm = VarMap::new();
    Vla::new(cfg, seeded_var_builder(&vm, 5)).unwrap()
}

/// Decoding by recomputing the whole teacher-forced forward pass once per token.
fn full_recompute(m: &Vla, batch: &Batch) -> (Vec<Vec<u32>>, Vec<f32>) {
    let b = batch.text_len.len();
    let s = m.config().action_tokens();
    let mut toks = vec![vec![0u32; s]; b];
    let mut logits_out = vec![0f32; b * s * 256];
    for j in 0..s {
        let flat: Vec<u32> = toks.iter().flatten().copied().collect();
        let bt = Batch {
            action_tokens: candle_core::Tensor::from_vec(flat, (b, s), &candle_core::Device::Cpu).unwrap(),
            ..batch.clone()
        };
        let logits = m.action_logits(&bt, false).unwrap().to_vec2::<f32>().unwrap();
        for i in 0..b {
            let row = &logits[i * s + j];
            toks[i][j] = argmax(row) as u32;
            logits_out[(i * s + j) * 256..][..256].copy_from_slice(row);
        }
    }
    (toks, logits_out)
}

fn flat(chunks: &[Vec<[u32; 7]>]) -> Vec<Vec<u32>> {
    chunks.iter().map(|c| c.iter().flatten().copied().collect()).collect()
}

fn check(cfg: &VlaConfig) {
    let m = model(cfg);
    let batch = common::random_batch(cfg, 5, 12, 21);
    let (toks, logits) = m
        .predict_with_logits(
            &batch.images,
            batch.wrist.as_ref(),
            batch.proprio.as_ref(),
            &batch.text_ids,
            &batch.text_len,
        )
        .unwrap();
    assert!(toks.iter().all(|c| c.len() == cfg.chunk), "one chunk of {} actions per sample", cfg.chunk);
    let (ref_toks, ref_logits) = full_recompute(&m, &batch);
    assert_eq!(flat(&toks), ref_toks);
    let logits = logits.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    let d = logits.iter().zip(&ref_logits).fold(0f32, |m, (a, b)| m.max((a - b).abs()));
    assert!(d < 1e-4, "max logit difference {d}");
    // The plain predict API agrees.
    let p = m
        .predict(&batch.images, batch.wrist.as_ref(), batch.proprio.as_ref(), &batch.text_ids, &batch.text_len)
        .unwrap();
    assert_eq!(p, toks);
}

#[test]
fn kv_cached_decoding_equals_full_recomputation() {
    check(&VlaConfig::tiny());
}

#[test]
fn kv_cached_decoding_equals_full_recomputation_with_wrist_and_proprio() {
    check(&VlaConfig { use_wrist: true, use_proprio: true, fused_attention: false, ..VlaConfig::tiny() });
}

#[test]
fn kv_cached_decoding_of_an_autoregressive_chunk_equals_full_recomputation() {
    check(&VlaConfig { chunk: 2, use_proprio: true, ..VlaConfig::tiny() });
}

#[test]
fn parallel_decoding_is_the_argmax_of_the_training_forward_pass() {
    // With query slots nothing is teacher-forced, so the one-pass recomputation of each token
    // sees the same inputs as the decoder: the two must agree token for token.
    check(&VlaConfig { chunk: 3, parallel_decoding: true, use_wrist: true, use_proprio: true, ..VlaConfig::tiny() });
    check(&VlaConfig { dropout: 0.0, ..VlaConfig::libero128() });
}

#[test]
fn results_do_not_depend_on_padding_or_batch_mates() {
    let cfg = VlaConfig::tiny();
    let m = model(&cfg);
    let batch = common::random_batch(&cfg, 6, 10, 33);
    let all = m.action_logits(&batch, false).unwrap().to_vec2::<f32>().unwrap();
    let p_all = m.predict(&batch.images, None, None, &batch.text_ids, &batch.text_len).unwrap();
    // Sample 2 alone, padded to 30 columns instead of 10.
    for i in [0usize, 2, 5] {
        let one = common::select(&batch, &[i], 30);
        let l = m.action_logits(&one, false).unwrap().to_vec2::<f32>().unwrap();
        for j in 0..7 {
            let d = l[j].iter().zip(&all[i * 7 + j]).fold(0f32, |m, (a, b)| m.max((a - b).abs()));
            assert!(d < 1e-4, "sample {i} token {j}: logits differ by {d} alone vs in the batch");
        }
        let p = m.predict(&one.images, None, None, &one.text_ids, &one.text_len).unwrap();
        assert_eq!(p[0], p_all[i], "sample {i}");
    }
}
