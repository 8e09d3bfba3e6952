//! Which head demos become sources, and which source each tail task grafts next (paper §IV:
//! "we begin by randomly selecting a pool of successful execution demonstrations from the
//! data-rich head tasks"). Both are seeded and pure, so a run is reproducible from its config.
//!
//! The pool is a seeded uniform subset of the head demos (all of them when `pool` is 0), kept in
//! the given order. Each tail task then gets the whole pool as an ordered candidate list: one
//! seeded shuffle of the pool, rotated by `k · n_aug` for tail task k. The first `n_aug`
//! candidates of different tail tasks are therefore disjoint whenever the pool holds at least
//! `tails · n_aug` segments (every graft comes from a different head demo), and a tail task whose
//! graft is dropped moves on to its next candidate.
use super::{ApaError, Result};
use rand::seq::SliceRandom;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

/// ChaCha8 stream ids, so the two draws never share random numbers.
const POOL_STREAM: u64 = 0xA9A_0001;
const ORDER_STREAM: u64 = 0xA9A_0002;

/// Indices into `0..n_head_demos` of the pool: `pool` of them drawn uniformly (seeded), in
/// increasing order; every index when `pool` is 0 or at least `n_head_demos`.
pub fn select_head_pool(n_head_demos: usize, pool: usize, seed: u64) -> Result<Vec<usize>> {
    if n_head_demos == 0 {
        return Err(ApaError::Parameter {
            name: "head pool",
            reason: "there are no head-task demos to draw from".into(),
        });
    }
    if pool == 0 || pool >= n_head_demos {
        return Ok((0..n_head_demos).collect());
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(POOL_STREAM);
    let mut idx = rand::seq::index::sample(&mut rng, n_head_demos, pool).into_vec();
    idx.sort_unstable();
    Ok(idx)
}

/// For each of `n_tails` tail tasks, the order in which it tries the `pool_len` pool segments
/// (indices into the pool); see the module docs.
pub fn candidate_order(pool_len: usize, n_tails: usize, n_aug: usize, seed: u64) -> Result<Vec<Vec<usize>>> {
    if pool_len == 0 {
        return Err(ApaError::Parameter { name: "head pool", reason: "the pool of head segments is empty".into() });
    }
    if n_aug == 0 {
        return Err(ApaError::Parameter { name: "n_aug", reason: "must be at least 1".into() });
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(ORDER_STREAM);
    let mut perm: Vec<usize> = (0..pool_len).collect();
    perm.shuffle(&mut rng);
    Ok((0..n_tails).map(|k| (0..pool_len).map(|i| perm[(k * n_aug + i) % pool_len]).collect()).collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashSet;

    #[test]
    fn pool_is_a_seeded_subset() {
        let a = select_head_pool(93, 20, 0).unwrap();
        assert_eq!(a.len(), 20);
        assert!(a.windows(2).all(|w| w[0] < w[1]) && a.iter().all(|&i| i < 93));
        assert_eq!(a, select_head_pool(93, 20, 0).unwrap());
        assert_ne!(a, select_head_pool(93, 20, 1).unwrap());
        assert_eq!(select_head_pool(5, 0, 3).unwrap(), vec![0, 1, 2, 3, 4]);
        assert_eq!(select_head_pool(5, 9, 3).unwrap().len(), 5);
        assert!(select_head_pool(0, 0, 0).is_err());
    }

    #[test]
    fn first_choices_are_disjoint_and_every_list_covers_the_pool() {
        let orders = candidate_order(93, 7, 6, 0).unwrap();
        assert_eq!(orders.len(), 7);
        let mut first = HashSet::new();
        for o in &orders {
            assert_eq!(o.iter().copied().collect::<HashSet<_>>().len(), 93, "a permutation of the pool");
            for &c in &o[..6] {
                assert!(first.insert(c), "segment {c} is the first choice of two tail tasks");
            }
        }
        assert_eq!(orders, candidate_order(93, 7, 6, 0).unwrap());
        assert_ne!(orders, candidate_order(93, 7, 6, 5).unwrap());
        // A small pool is shared round-robin.
        let small = candidate_order(4, 3, 2, 0).unwrap();
        assert_eq!(small[0][2..4], small[1][..2]);
        assert!(candidate_order(0, 3, 2, 0).is_err());
        assert!(candidate_order(4, 3, 0, 0).is_err());
    }
}
