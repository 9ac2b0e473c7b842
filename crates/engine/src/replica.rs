//! Read replicas: the primary's state feed ([`tdsearch_nats::Feed`]) in both directions.
//!
//! - On the **primary** (an engine on the NATS queue), the store's change log is on, and
//!   [`Engine::publish_changes`] (a thread of the [`crate::WorkerPool`]) drains it: for every
//!   shape or collection named there it publishes the entity's current state (its mesh put in
//!   the bucket first), then forgets the entries. A crash between the two republishes.
//! - On a **replica** (`QueueBackend::Follow`), [`Engine::follow_feed`] (also a pool thread)
//!   reads the feed from its position, imports each state into its own store (the mesh copied
//!   from the bucket first), updates the in-memory index as the primary's own writes would,
//!   and then records the position (flushed). Re-applying a state is harmless, so a crash
//!   between an import and its position only repeats work.

use std::sync::Mutex;
use std::time::Duration;

use tdsearch_nats::{Feed, FeedEntry, FeedSubject};
use tdsearch_queue::QueueError;
use tdsearch_store::{
    decode_collection_state, encode_collection_state, now_ms, Changed, ContentHash, ShapeState,
    DEFAULT_COLLECTION,
};

use crate::engine::Engine;
use crate::error::EngineError;

/// Change-log entries (or feed messages) taken per round.
pub(crate) const FEED_BATCH: usize = 256;

/// Where an engine stands towards read replicas.
pub(crate) enum FeedRole {
    /// No feed: the embedded queue.
    None,
    /// The primary: publishes its changes.
    Primary(Feed),
    /// A read replica following a primary's feed.
    Replica(Feed, Mutex<ReplicaState>),
}

/// A replica's progress, in memory (the position is also in its store).
#[derive(Debug, Default, Clone)]
pub(crate) struct ReplicaState {
    position: u64,
    /// Messages the server held after the last one applied, when it was delivered.
    behind: u64,
    /// The primary's clock when it published the last message applied.
    last_published_ms: u64,
    /// How long the last applied message took from the primary's publish to its import.
    last_apply_lag_ms: u64,
    applied: u64,
    caught_up: bool,
    last_error: Option<String>,
}

/// A read replica's progress, as `/readyz` reports it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ReplicaStatus {
    /// The last feed sequence applied.
    pub position: u64,
    /// Feed messages not yet applied (as of the last read): 0 when caught up.
    pub behind: u64,
    /// When behind, how old the last applied state is (ms): an upper bound on how far this
    /// replica's answers trail the primary's; 0 when caught up, `None` while this process
    /// has applied nothing and is behind.
    pub lag_ms: Option<u64>,
    /// From the primary's publish to this replica's import, for the last message (ms).
    pub last_apply_lag_ms: u64,
    /// Messages applied since this process started.
    pub applied: u64,
    /// Whether this process has reached the end of the feed at least once (a replica is
    /// ready from then on).
    pub caught_up: bool,
    /// The last error reading or applying the feed, if the last round failed.
    pub last_error: Option<String>,
}

fn feed_err(step: &'static str) -> impl Fn(QueueError) -> EngineError {
    move |e| EngineError::queue(step, e)
}

fn store_err(step: &'static str) -> impl Fn(tdsearch_store::StoreError) -> EngineError {
    move |e| EngineError::store(step, e)
}

impl Engine {
    /// Whether this engine is a read replica (it takes no writes: its shapes come from the
    /// primary's feed).
    pub fn is_replica(&self) -> bool {
        matches!(self.feed_role(), FeedRole::Replica(..))
    }

    /// A replica's progress (`None` on any other engine).
    pub fn replica_status(&self) -> Option<ReplicaStatus> {
        let FeedRole::Replica(_, state) = self.feed_role() else { return None };
        let s = state.lock().unwrap_or_else(|e| e.into_inner()).clone();
        let lag_ms = match (s.behind, s.last_published_ms) {
            (0, _) => Some(0),
            (_, 0) => None,
            (_, t) => Some(now_ms().saturating_sub(t)),
        };
        Some(ReplicaStatus {
            position: s.position,
            behind: s.behind,
            lag_ms,
            last_apply_lag_ms: s.last_apply_lag_ms,
            applied: s.applied,
            caught_up: s.caught_up,
            last_error: s.last_error,
        })
    }

    /// The primary's round: publishes the current state of up to [`FEED_BATCH`] entities the
    /// change log names, then forgets those entries. Returns how many entries it took (0: the
    /// log is empty, or this engine publishes no feed).
    ///
    /// # Errors
    /// [`EngineError::Queue`] / [`EngineError::Store`]: nothing is forgotten, the next round
    /// publishes again.
    pub fn publish_changes(&self) -> Result<usize, EngineError> {
        let FeedRole::Primary(feed) = self.feed_role() else { return Ok(0) };
        let store = self.store();
        let entries = store.changes(FEED_BATCH).map_err(store_err("reading the change log"))?;
        let mut done: Vec<&Changed> = Vec::with_capacity(entries.len());
        for (_, what) in &entries {
            if done.contains(&what) {
                continue;
            }
            match what {
                Changed::Shape(id) => {
                    let state = store.export_shape(*id).map_err(store_err("exporting a shape"))?;
                    match state {
                        Some(s) => {
                            let hash = s.record.mesh_hash;
                            let bytes = s.encode();
                            let mesh =
                                store.mesh_blob(&hash).map_err(store_err("reading a mesh"))?;
                            if feed.fits(bytes.len() + mesh.len()) {
                                // Small meshes travel with their state: a replica needs no
                                // bucket read (each costs a consumer on the bucket's stream).
                                feed.publish(&FeedSubject::Shape(*id), Some(&bytes), Some(&mesh))
                            } else {
                                feed.ensure_mesh(&hash, || Ok(mesh))
                                    .map_err(feed_err("putting a mesh in the bucket"))?;
                                feed.publish(&FeedSubject::Shape(*id), Some(&bytes), None)
                            }
                        }
                        None => feed.publish(&FeedSubject::Shape(*id), None, None),
                    }
                }
                Changed::Collection(name) => {
                    let rec = store.collection(name).map_err(store_err("reading a collection"))?;
                    let bytes = rec.as_ref().map(encode_collection_state);
                    feed.publish(&FeedSubject::Collection(name.clone()), bytes.as_deref(), None)
                }
            }
            .map_err(feed_err("publishing to the feed"))?;
            done.push(what);
        }
        let seqs: Vec<u64> = entries.iter().map(|(s, _)| *s).collect();
        store.forget_changes(&seqs).map_err(store_err("forgetting published changes"))?;
        if !entries.is_empty() {
            metrics::counter!("tdsearch_feed_published_total").increment(done.len() as u64);
        }
        Ok(entries.len())
    }

    /// The replica's round: reads up to [`FEED_BATCH`] feed messages after its position
    /// (waiting up to `wait` for the first), applies them, and records the new position
    /// (flushed). Returns how many it applied.
    ///
    /// # Errors
    /// [`EngineError::Queue`] / [`EngineError::Store`]; what was applied before the error is
    /// kept, and the next round starts after the last message applied.
    pub fn follow_feed(&self, wait: Duration) -> Result<usize, EngineError> {
        let FeedRole::Replica(feed, state) = self.feed_role() else { return Ok(0) };
        let position = state.lock().unwrap_or_else(|e| e.into_inner()).position;
        let result = feed.read(position, FEED_BATCH, wait).map_err(feed_err("reading the feed"));
        let entries = match result {
            Ok(e) => e,
            Err(e) => {
                state.lock().unwrap_or_else(|p| p.into_inner()).last_error = Some(e.to_string());
                return Err(e);
            }
        };
        let mut applied = 0;
        let mut outcome = Ok(());
        let mut last: Option<&FeedEntry> = None;
        for e in &entries {
            if let Err(err) = self.apply_feed_entry(feed, e) {
                outcome = Err(err);
                break;
            }
            applied += 1;
            last = Some(e);
        }
        if let Some(e) = last {
            let store = self.store();
            store.set_feed_position(e.seq).map_err(store_err("recording the feed position"))?;
            store.flush().map_err(store_err("flush"))?;
            let mut s = state.lock().unwrap_or_else(|p| p.into_inner());
            s.position = e.seq;
            s.behind = e.behind;
            s.last_published_ms = e.published_ms;
            s.last_apply_lag_ms = now_ms().saturating_sub(e.published_ms);
            s.applied += applied as u64;
            s.caught_up |= e.behind == 0 && applied == entries.len();
            metrics::counter!("tdsearch_feed_applied_total").increment(applied as u64);
            self.notify_completions();
        } else if entries.is_empty() {
            let mut s = state.lock().unwrap_or_else(|p| p.into_inner());
            s.behind = 0;
            s.caught_up = true;
        }
        let mut s = state.lock().unwrap_or_else(|p| p.into_inner());
        match &outcome {
            Ok(()) => s.last_error = None,
            Err(e) => s.last_error = Some(e.to_string()),
        }
        outcome.map(|()| applied)
    }

    /// Imports one feed message into the store and the in-memory indexes.
    fn apply_feed_entry(&self, feed: &Feed, e: &FeedEntry) -> Result<(), EngineError> {
        let store = self.store();
        match (&e.subject, &e.state) {
            (FeedSubject::Shape(id), Some(bytes)) => {
                let state = ShapeState::decode(bytes).map_err(store_err("a feed shape state"))?;
                let rec = &state.record;
                if rec.id != *id {
                    tracing::warn!(seq = e.seq, shape = %id, "a feed state of another shape skipped");
                    return Ok(());
                }
                if rec.collection != DEFAULT_COLLECTION
                    && self.collection_descriptor(&rec.collection).is_err()
                {
                    tracing::warn!(seq = e.seq, shape = %id, collection = %rec.collection,
                        "a feed shape of an unknown collection skipped");
                    return Ok(());
                }
                let hash = rec.mesh_hash;
                if !store.has_mesh_blob(&hash).map_err(store_err("checking a mesh"))? {
                    let mesh = match &e.mesh {
                        Some(m) => m.clone(),
                        None => match feed.mesh(&hash) {
                            Ok(m) => m,
                            // A stale state: the shape changed or was deleted since (its mesh
                            // then swept from the bucket); the newer message comes later in
                            // the feed, so this one is skipped rather than retried for ever.
                            Err(err) => match feed.latest_seq(&e.subject) {
                                Ok(Some(newer)) if newer > e.seq => {
                                    tracing::info!(seq = e.seq, newer, shape = %id,
                                        "a superseded feed state whose mesh is gone skipped");
                                    return Ok(());
                                }
                                _ => return Err(feed_err("copying a mesh")(err)),
                            },
                        },
                    };
                    if ContentHash::of(&mesh) != hash {
                        return Err(EngineError::Config(format!(
                            "the bucket's mesh {hash} does not have that hash"
                        )));
                    }
                    store.put_mesh_blob(&hash, &mesh).map_err(store_err("storing a mesh"))?;
                }
                store.import_shape(&state).map_err(store_err("importing a shape"))?;
                self.replicated_shape(&state);
            }
            (FeedSubject::Shape(id), None) => {
                self.delete_here(*id)?;
            }
            (FeedSubject::Collection(name), Some(bytes)) => {
                let c =
                    decode_collection_state(bytes).map_err(store_err("a feed collection state"))?;
                if &c.name != name {
                    tracing::warn!(seq = e.seq, "a feed state of another collection skipped");
                    return Ok(());
                }
                store.import_collection(&c).map_err(store_err("importing a collection"))?;
                self.replicated_collection(c);
            }
            (FeedSubject::Collection(name), None) => match self.delete_collection_here(name) {
                Ok(_) | Err(EngineError::NotFound(_)) => {}
                Err(e) => return Err(e),
            },
            (FeedSubject::Config, state) => {
                let theirs = state.as_deref().map(String::from_utf8_lossy);
                if theirs.as_deref().is_some_and(|d| d != self.spec_id()) {
                    tracing::error!(primary = ?theirs, replica = %self.spec_id(),
                        "the primary's default descriptor differs from this replica's: \
                         unscoped searches with a mesh will not match its vectors");
                }
            }
        }
        Ok(())
    }

    /// Publishes this primary's default descriptor id (a replica checks it against its own).
    pub(crate) fn publish_config(&self) -> Result<(), EngineError> {
        if let FeedRole::Primary(feed) = self.feed_role() {
            feed.publish(&FeedSubject::Config, Some(self.spec_id().as_bytes()), None)
                .map_err(feed_err("publishing the feed's settings"))?;
        }
        Ok(())
    }
}

/// A replica's feed, checked against the primary's settings, and its position.
pub(crate) fn open_replica(
    store: &tdsearch_store::Store,
    feed: Feed,
    spec_id: &str,
) -> Result<FeedRole, EngineError> {
    match feed.latest(&FeedSubject::Config).map_err(feed_err("reading the feed's settings"))? {
        Some(theirs) if theirs != spec_id.as_bytes() => {
            return Err(EngineError::Config(format!(
                "the primary describes shapes with `{}` and this replica with `{spec_id}`: \
                 set the same descriptor.spec on both",
                String::from_utf8_lossy(&theirs)
            )))
        }
        _ => {}
    }
    store.mark_follower(spec_id).map_err(store_err("marking the store a replica"))?;
    let position = store.feed_position().map_err(store_err("reading the feed position"))?;
    let head = feed.head().map_err(feed_err("reading the feed's state"))?;
    let state =
        ReplicaState { position, behind: head.saturating_sub(position), ..ReplicaState::default() };
    Ok(FeedRole::Replica(feed, Mutex::new(state)))
}
