//! A byte-bounded least-recently-used cache, shared by a dataset's loader threads, for what a
//! random frame read would otherwise redo each time: the decoded image rows of a parquet row
//! group (arrow-rs's synchronous reader fetches and decompresses a whole column chunk to hand
//! back one row) and decoded video frames.
//!
//! Values are `Arc`s, so a hit costs a hash lookup and a reference count under the lock; the
//! decoding that fills a miss runs outside it (two threads missing on the same entry both
//! decode it, and the second insert replaces the first). Eviction scans for the oldest entry:
//! entries are row groups or frames of hundreds of KB each, so a budget holds at most a few
//! thousand of them and the scan costs far less than the decode it follows.

use std::collections::HashMap;
use std::hash::Hash;
use std::sync::{Arc, Mutex};

struct Slot<V> {
    value: Arc<V>,
    bytes: usize,
    used: u64,
}

struct Inner<K, V> {
    map: HashMap<K, Slot<V>>,
    bytes: usize,
    clock: u64,
}

/// Up to `budget` bytes of values, least recently used evicted first. A budget of 0 caches nothing.
pub struct Cache<K, V> {
    budget: usize,
    inner: Mutex<Inner<K, V>>,
}

impl<K: Hash + Eq + Clone, V> Cache<K, V> {
    pub fn new(budget: usize) -> Self {
        Self { budget, inner: Mutex::new(Inner { map: HashMap::new(), bytes: 0, clock: 0 }) }
    }

    pub fn budget(&self) -> usize {
        self.budget
    }

    /// The value under `key`, marked as just used.
    pub fn get(&self, key: &K) -> Option<Arc<V>> {
        let mut g = self.inner.lock().ok()?;
        g.clock += 1;
        let now = g.clock;
        let slot = g.map.get_mut(key)?;
        slot.used = now;
        Some(slot.value.clone())
    }

    /// Stores `value` (counted as `bytes`), evicting the least recently used entries to stay
    /// within the budget. A value larger than the whole budget is not stored.
    pub fn insert(&self, key: K, value: Arc<V>, bytes: usize) {
        if bytes > self.budget {
            return;
        }
        let Ok(mut g) = self.inner.lock() else { return };
        g.clock += 1;
        let used = g.clock;
        if let Some(old) = g.map.insert(key, Slot { value, bytes, used }) {
            g.bytes -= old.bytes;
        }
        g.bytes += bytes;
        while g.bytes > self.budget {
            let Some(oldest) = g.map.iter().min_by_key(|(_, s)| s.used).map(|(k, _)| k.clone()) else { break };
            if let Some(s) = g.map.remove(&oldest) {
                g.bytes -= s.bytes;
            }
        }
    }

    /// (entries, bytes) held now.
    pub fn usage(&self) -> (usize, usize) {
        self.inner.lock().map(|g| (g.map.len(), g.bytes)).unwrap_or((0, 0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn least_recently_used_entries_go_first_and_the_budget_holds() {
        let c: Cache<u32, &str> = Cache::new(10);
        c.insert(1, Arc::new("a"), 4);
        c.insert(2, Arc::new("b"), 4);
        assert_eq!(c.get(&1).as_deref(), Some(&"a")); // 1 is now newer than 2
        c.insert(3, Arc::new("c"), 4); // 12 > 10: evicts 2
        assert!(c.get(&2).is_none());
        assert_eq!(c.get(&1).as_deref(), Some(&"a"));
        assert_eq!(c.get(&3).as_deref(), Some(&"c"));
        assert_eq!(c.usage(), (2, 8));
        // replacing a key counts its bytes once
        c.insert(3, Arc::new("d"), 2);
        assert_eq!(c.usage(), (2, 6));
        assert_eq!(c.get(&3).as_deref(), Some(&"d"));
        // too large for the whole budget: not stored, nothing evicted
        c.insert(4, Arc::new("e"), 11);
        assert!(c.get(&4).is_none());
        assert_eq!(c.usage(), (2, 6));
    }

    #[test]
    fn a_zero_budget_caches_nothing() {
        let c: Cache<u32, u32> = Cache::new(0);
        c.insert(1, Arc::new(1), 1);
        assert!(c.get(&1).is_none());
        assert_eq!(c.usage(), (0, 0));
    }
}
