//! Synthetic batches shared by the integration tests.
#![allow(dead_code)]

use candle_core::{Device, Tensor};
use model::{Batch, VlaConfig, PROPRIO_DIM};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A batch of `b` random samples: images in [0, 1], texts of random length in 1..=max_len,
/// random action tokens (chunk x 7 per sample); wrist / proprio filled when the config uses them.
pub fn random_batch(cfg: &VlaConfig, b: usize, max_len: usize, seed: u64) -> Batch {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let dev = Device::Cpu;
    let s = cfg.image_size;
    let img = |rng: &mut ChaCha8Rng| {
        let v: Vec<f32> = (0..b * 3 * s * s).map(|_| rng.random::<f32>()).collect();
        Tensor::from_vec(v, (b, 3, s, s), &dev).unwrap()
    };
    let images = img(&mut rng);
    let wrist = cfg.use_wrist.then(|| img(&mut rng));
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
    let text_ids = Tensor::from_vec(ids, (b, max_len), &dev).unwrap();
    let n_act = cfg.action_tokens();
    let acts: Vec<u32> = (0..b * n_act).map(|_| rng.random_range(0..256)).collect();
    let action_tokens = Tensor::from_vec(acts, (b, n_act), &dev).unwrap();
    Batch { images, wrist, proprio, text_ids, text_len, action_tokens }
}

/// Rows `idx` of a batch, with the text re-padded to `pad_to` columns.
pub fn select(batch: &Batch, idx: &[usize], pad_to: usize) -> Batch {
    let dev = Device::Cpu;
    let ix = Tensor::new(idx.iter().map(|&i| i as u32).collect::<Vec<_>>(), &dev).unwrap();
    let pick = |t: &Tensor| t.index_select(&ix, 0).unwrap();
    let rows = batch.text_ids.to_vec2::<u32>().unwrap();
    let mut ids = Vec::new();
    for &i in idx {
        let mut r = rows[i].clone();
        r.resize(pad_to, 0);
        ids.extend(r);
    }
    Batch {
        images: pick(&batch.images),
        wrist: batch.wrist.as_ref().map(pick),
        proprio: batch.proprio.as_ref().map(pick),
        text_ids: Tensor::from_vec(ids, (idx.len(), pad_to), &dev).unwrap(),
        text_len: idx.iter().map(|&i| batch.text_len[i]).collect(),
        action_tokens: pick(&batch.action_tokens),
    }
}
