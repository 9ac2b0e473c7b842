//! The job queue of tdsearch on NATS JetStream: [`NatsQueue`] implements
//! [`tdsearch_queue::JobQueue`] (and passes its shared [`tdsearch_queue::suite`]) with jobs on a
//! replicated work-queue stream, meshes in a JetStream object store and results on a second
//! stream, so descriptor workers run as separate processes on any number of hosts
//! (`tdsearch worker`). The API node (the primary) keeps the shape and job records in its sled
//! store, as the embedded queue does; JetStream carries the work.
//!
//! [`testing`] starts a real `nats-server` for tests.

mod feed;
mod queue;
pub mod testing;
mod wire;

pub use crate::feed::{Feed, FeedEntry, FeedSubject};
pub use crate::queue::{NatsOptions, NatsQueue};
