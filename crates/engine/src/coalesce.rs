//! Group commit for exact scans: concurrent unfiltered exact searches of one descriptor id
//! share one pass over the vectors ([`FlatIndex::search_batch`](tdsearch_index::FlatIndex::search_batch)).
//!
//! There is no timer. A search that finds no scan running leads: it takes every search queued
//! so far (itself included, up to `max_batch`), scans for all of them, hands each its answer
//! and wakes the others. Searches that arrive during a scan queue up, and the first of them to
//! wake after it leads the next one. An idle service therefore scans a lone query at once (no
//! added latency), and a loaded one batches as many queries as arrived during one scan: the
//! "window" is the previous scan's duration, which is what a fixed timer would have to guess.
//!
//! A leader that panics in the scan hands every search of its batch an error (no follower
//! waits forever) and lets the next search lead.

use std::collections::{HashMap, VecDeque};
use std::sync::{Arc, Condvar, Mutex, MutexGuard, PoisonError};

use tdsearch_store::ShapeId;

use crate::EngineError;

/// One search of a batch.
#[derive(Debug, Clone)]
pub(crate) struct Query {
    pub(crate) vector: Vec<f32>,
    pub(crate) k: usize,
    pub(crate) exclude: Option<ShapeId>,
}

/// The queue of one descriptor id.
#[derive(Default)]
struct Lane {
    state: Mutex<LaneState>,
    wake: Condvar,
}

#[derive(Default)]
struct LaneState {
    next: u64,
    pending: VecDeque<(u64, Query)>,
    done: HashMap<u64, Result<Vec<tdsearch_index::Neighbor<ShapeId>>, EngineError>>,
    scanning: bool,
}

/// The lanes, one per descriptor id (created on first use; there are few descriptor ids).
#[derive(Default)]
pub(crate) struct Coalescer {
    lanes: Mutex<HashMap<String, Arc<Lane>>>,
}

fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(PoisonError::into_inner)
}

/// Answers the batch a leader took if its scan panicked, and frees the lane.
struct LeadGuard<'a> {
    lane: &'a Lane,
    seqs: Vec<u64>,
    /// The leader's own search: its thread unwinds, nobody will collect an answer for it.
    leader: u64,
    armed: bool,
}

impl Drop for LeadGuard<'_> {
    fn drop(&mut self) {
        if !self.armed {
            return;
        }
        let mut st = lock(&self.lane.state);
        for &s in self.seqs.iter().filter(|&&s| s != self.leader) {
            st.done.insert(s, Err(EngineError::Index("the exact scan panicked".into())));
        }
        st.scanning = false;
        drop(st);
        self.lane.wake.notify_all();
    }
}

impl Coalescer {
    /// The neighbours of `query` in `lane`, from a scan shared with the searches queued beside
    /// it. `scan` answers a batch in order (one result per query); it runs on the calling
    /// thread of whichever search leads, without any lock of the coalescer held.
    pub(crate) fn search(
        &self,
        lane: &str,
        query: Query,
        max_batch: usize,
        scan: impl Fn(&[Query]) -> Vec<Result<Vec<tdsearch_index::Neighbor<ShapeId>>, EngineError>>,
    ) -> Result<Vec<tdsearch_index::Neighbor<ShapeId>>, EngineError> {
        let lane = {
            let mut lanes = lock(&self.lanes);
            match lanes.get(lane) {
                Some(l) => Arc::clone(l),
                None => Arc::clone(lanes.entry(lane.to_owned()).or_default()),
            }
        };
        let mut st = lock(&lane.state);
        let me = st.next;
        st.next += 1;
        st.pending.push_back((me, query));
        loop {
            if let Some(answer) = st.done.remove(&me) {
                return answer;
            }
            if st.scanning {
                st = lane.wake.wait(st).unwrap_or_else(PoisonError::into_inner);
                continue;
            }
            // Lead: the oldest searches first, so every search is in some leader's batch.
            st.scanning = true;
            let take = st.pending.len().min(max_batch.max(1));
            let (seqs, batch): (Vec<u64>, Vec<Query>) = st.pending.drain(..take).unzip();
            drop(st);
            let mut guard = LeadGuard { lane: &lane, seqs, leader: me, armed: true };
            let answers = scan(&batch);
            debug_assert_eq!(answers.len(), batch.len());
            st = lock(&lane.state);
            guard.armed = false;
            for (s, a) in guard.seqs.iter().zip(answers) {
                st.done.insert(*s, a);
            }
            st.scanning = false;
            lane.wake.notify_all();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicUsize, Ordering};
    use std::time::Duration;
    use tdsearch_index::Neighbor;

    fn answer(batch: &[Query]) -> Vec<Result<Vec<Neighbor<ShapeId>>, EngineError>> {
        // Each query's answer names its own k, so a mixed-up hand-out is seen.
        batch
            .iter()
            .map(|q| {
                Ok(vec![Neighbor { key: ShapeId::from_u128(q.k as u128), distance: q.vector[0] }])
            })
            .collect()
    }

    #[test]
    fn a_lone_search_scans_at_once_and_many_share_scans() {
        let c = Coalescer::default();
        let scans = AtomicUsize::new(0);
        let q = |k| Query { vector: vec![k as f32], k, exclude: None };
        let one = c.search("d", q(3), 64, |b| {
            scans.fetch_add(1, Ordering::SeqCst);
            answer(b)
        });
        assert_eq!(one.unwrap()[0].key, ShapeId::from_u128(3));
        assert_eq!(scans.load(Ordering::SeqCst), 1);
        // 200 searches from 16 threads, each scan slow enough for others to queue behind it.
        let scans = AtomicUsize::new(0);
        let biggest = AtomicUsize::new(0);
        std::thread::scope(|s| {
            for t in 0..16usize {
                let (c, scans, biggest) = (&c, &scans, &biggest);
                s.spawn(move || {
                    for i in 0..25 {
                        let k = t * 100 + i + 1;
                        let got = c
                            .search("d", q(k), 8, |b| {
                                scans.fetch_add(1, Ordering::SeqCst);
                                biggest.fetch_max(b.len(), Ordering::SeqCst);
                                std::thread::sleep(Duration::from_millis(2));
                                answer(b)
                            })
                            .unwrap();
                        assert_eq!(got[0].key, ShapeId::from_u128(k as u128));
                        assert_eq!(got[0].distance, k as f32);
                    }
                });
            }
        });
        let (n, big) = (scans.load(Ordering::SeqCst), biggest.load(Ordering::SeqCst));
        assert!(n <= 200, "{n} scans for 400 searches: too little was shared");
        assert!((2..=8).contains(&big), "largest batch {big} (limit 8)");
    }

    #[test]
    fn a_panicking_scan_fails_its_batch_and_frees_the_lane() {
        let c = Coalescer::default();
        let q = Query { vector: vec![1.0], k: 1, exclude: None };
        let r = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
            c.search("d", q.clone(), 4, |_| panic!("boom"))
        }));
        assert!(r.is_err());
        let ok = c.search("d", q, 4, answer).unwrap();
        assert_eq!(ok[0].key, ShapeId::from_u128(1));
    }
}
