//! [`Feed`]: the primary's state feed, from which read replicas build their store and index.
//!
//! One JetStream stream, `PREFIX_FEED`, with limits retention and **one message per subject**
//! (`max_messages_per_subject = 1`): the subject names an entity (`prefix.feed.s.<shape id>`,
//! `prefix.feed.c.<collection>`, `prefix.feed.config`), the message is that entity's whole
//! current state in the store's own encoding (`tdsearch_store::ShapeState`), or a tombstone
//! (header `Tdsearch-Deleted`). So the stream is a compacted change log: it holds the latest
//! state of every entity that ever existed, a replica started from nothing reads each once,
//! and a replica that stopped at sequence `s` resumes from `s + 1` and sees every entity that
//! changed since (each one's latest message is after `s`). A state larger than one message
//! goes to the mesh bucket (object `feed-<subject>`, overwritten by later states of the same
//! entity; a reader that finds it gone skips the message: a later one supersedes it).
//!
//! The primary publishes; a replica reads with an ordered consumer (no acknowledgements, no
//! server-side state: its position is its own, kept in its store).

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use async_nats::jetstream::{
    self,
    consumer::{pull, DeliverPolicy},
    message::PublishMessage,
    object_store::ObjectStore,
    stream::{RetentionPolicy, Stream},
};
use futures_util::StreamExt;
use tdsearch_queue::{ContentHash, QueueError, ShapeId};
use tokio::io::AsyncReadExt;

use crate::queue::NatsOptions;

/// Header of a tombstone: the entity was deleted.
const DELETED: &str = "Tdsearch-Deleted";
/// Header naming the bucket object that holds a state too large for one message.
const OBJECT: &str = "Tdsearch-Feed-Object";
/// Header with the primary's clock when it published the message (ms since the epoch).
const PUBLISHED_MS: &str = "Tdsearch-Published-Ms";
/// Header of a message that carries the shape's mesh before its state: the mesh's length.
const MESH_LEN: &str = "Tdsearch-Mesh-Len";
/// How long a read waits for each message after the first.
const NEXT_WAIT: Duration = Duration::from_millis(5);

fn tr<E: std::fmt::Display>(step: &'static str) -> impl Fn(E) -> QueueError {
    move |e| QueueError::Transport(format!("{step}: {e}"))
}

/// What a feed message is about.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum FeedSubject {
    /// A shape (its state: `tdsearch_store::ShapeState`'s bytes).
    Shape(ShapeId),
    /// A collection other than the default (`tdsearch_store::encode_collection_state`).
    Collection(String),
    /// The primary's settings a replica must share (its default descriptor id, UTF-8).
    Config,
}

/// One message of the feed.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FeedEntry {
    /// Its stream sequence: a replica's position once it is applied.
    pub seq: u64,
    /// What it is about.
    pub subject: FeedSubject,
    /// The entity's state, `None` for a tombstone.
    pub state: Option<Vec<u8>>,
    /// The shape's mesh file, when it was small enough to travel with its state (else it is
    /// in the bucket: [`Feed::mesh`]).
    pub mesh: Option<Vec<u8>>,
    /// The primary's clock when it published it (ms since the epoch).
    pub published_ms: u64,
    /// Messages after this one the server held when it was delivered (the reader's lag).
    pub behind: u64,
}

/// The state feed on NATS JetStream (see the module documentation).
#[derive(Clone)]
pub struct Feed {
    inner: Arc<Inner>,
}

struct Inner {
    rt: Option<tokio::runtime::Runtime>,
    handle: tokio::runtime::Handle,
    js: jetstream::Context,
    stream: Stream,
    meshes: ObjectStore,
    max_payload: usize,
    opts: NatsOptions,
    /// A replica's open ordered consumer and the sequence it delivered last.
    reader: Mutex<Option<(u64, pull::Ordered)>>,
}

impl Drop for Inner {
    fn drop(&mut self) {
        if let Some(rt) = self.rt.take() {
            rt.shutdown_background();
        }
    }
}

impl std::fmt::Debug for Feed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Feed")
            .field("urls", &self.inner.opts.urls)
            .field("prefix", &self.inner.opts.prefix)
            .finish_non_exhaustive()
    }
}

impl Feed {
    /// Connects and creates the feed stream (and the mesh bucket) if missing.
    ///
    /// # Errors
    /// [`QueueError::Transport`] when the server cannot be reached or refuses the setup.
    pub fn connect(opts: NatsOptions) -> Result<Feed, QueueError> {
        opts.validate().map_err(QueueError::Transport)?;
        let rt = crate::queue::client_runtime("tdsearch-feed")?;
        let handle = rt.handle().clone();
        let o = opts.clone();
        let (js, stream, meshes, max_payload) = rt.block_on(async move {
            let (js, max_payload) = crate::queue::connect_jetstream(&o, "tdsearch-feed").await?;
            let stream = js
                .get_or_create_stream(jetstream::stream::Config {
                    name: o.stream_name("FEED"),
                    subjects: vec![o.feed_subject(">")],
                    retention: RetentionPolicy::Limits,
                    max_messages_per_subject: 1,
                    storage: jetstream::stream::StorageType::File,
                    num_replicas: o.replicas,
                    ..Default::default()
                })
                .await
                .map_err(tr("creating the feed stream"))?;
            let meshes = crate::queue::mesh_bucket(&js, &o).await?;
            Ok::<_, QueueError>((js, stream, meshes, max_payload))
        })?;
        Ok(Feed {
            inner: Arc::new(Inner {
                rt: Some(rt),
                handle,
                js,
                stream,
                meshes,
                max_payload,
                opts,
                reader: Mutex::new(None),
            }),
        })
    }

    fn run<F: std::future::Future>(&self, f: F) -> F::Output {
        self.inner.handle.block_on(f)
    }

    fn subject(&self, s: &FeedSubject) -> String {
        let o = &self.inner.opts;
        match s {
            FeedSubject::Shape(id) => o.feed_subject(&format!("s.{id}")),
            FeedSubject::Collection(name) => o.feed_subject(&format!("c.{name}")),
            FeedSubject::Config => o.feed_subject("config"),
        }
    }

    fn parse_subject(&self, subject: &str) -> Option<FeedSubject> {
        let rest = subject.strip_prefix(&self.inner.opts.feed_subject(""))?;
        if rest == "config" {
            return Some(FeedSubject::Config);
        }
        if let Some(id) = rest.strip_prefix("s.") {
            return id.parse().ok().map(FeedSubject::Shape);
        }
        rest.strip_prefix("c.").map(|n| FeedSubject::Collection(n.to_owned()))
    }

    /// Whether a message of `bytes` fits in one NATS message (with room for headers).
    pub fn fits(&self, bytes: usize) -> bool {
        bytes + 2048 <= self.inner.max_payload
    }

    /// Publishes an entity's state (`None`: it was deleted), with a shape's mesh file in the
    /// same message when given (check [`Feed::fits`] first), and waits until the server
    /// stored it. Returns its sequence.
    ///
    /// # Errors
    /// [`QueueError::Transport`].
    pub fn publish(
        &self,
        about: &FeedSubject,
        state: Option<&[u8]>,
        mesh: Option<&[u8]>,
    ) -> Result<u64, QueueError> {
        let subject = self.subject(about);
        let now = tdsearch_store::now_ms().to_string();
        let object = format!("feed-{subject}");
        let publish = match (state, mesh) {
            (Some(b), Some(m)) => {
                let len = m.len().to_string();
                PublishMessage::build()
                    .payload([m, b].concat().into())
                    .header(MESH_LEN, len.as_str())
            }
            (None, _) => {
                // A large earlier state's object goes with the entity.
                let _ = self.run(self.inner.meshes.delete(&object));
                PublishMessage::build().header(DELETED, "1")
            }
            (Some(b), None) if !self.fits(b.len()) => {
                self.run(self.inner.meshes.put(object.as_str(), &mut &b[..]))
                    .map_err(tr("storing a large feed state"))?;
                PublishMessage::build().header(OBJECT, object.as_str())
            }
            (Some(b), None) => PublishMessage::build().payload(b.to_vec().into()),
        };
        let publish = publish.header(PUBLISHED_MS, now.as_str());
        self.run(async {
            let ack = self.inner.js.send_publish(subject, publish).await?;
            ack.await.map(|a| a.sequence)
        })
        .map_err(tr("publishing to the feed"))
    }

    /// Puts a mesh in the bucket unless it is there (`bytes` is called only then), so a
    /// replica can copy it.
    ///
    /// # Errors
    /// [`QueueError::Transport`], or `bytes`'s error.
    pub fn ensure_mesh(
        &self,
        hash: &ContentHash,
        bytes: impl FnOnce() -> Result<Vec<u8>, QueueError>,
    ) -> Result<(), QueueError> {
        let name = crate::queue::mesh_object(hash);
        let there = self.run(async {
            matches!(self.inner.meshes.info(&name).await, Ok(info) if !info.deleted)
        });
        if there {
            return Ok(());
        }
        let b = bytes()?;
        self.run(self.inner.meshes.put(name.as_str(), &mut &b[..]))
            .map(|_| ())
            .map_err(tr("storing a mesh in the bucket"))
    }

    /// A mesh from the bucket.
    ///
    /// # Errors
    /// [`QueueError::Transport`] (a missing mesh too).
    pub fn mesh(&self, hash: &ContentHash) -> Result<Vec<u8>, QueueError> {
        let name = crate::queue::mesh_object(hash);
        self.run(crate::queue::read_whole(&self.inner.meshes, &name))
            .map_err(|e| QueueError::Transport(format!("reading mesh {hash} from the bucket: {e}")))
    }

    /// The last sequence the stream holds (0 when empty): where a replica is caught up.
    ///
    /// # Errors
    /// [`QueueError::Transport`].
    pub fn head(&self) -> Result<u64, QueueError> {
        self.run(self.inner.stream.get_info())
            .map(|i| i.state.last_sequence)
            .map_err(tr("reading the feed's state"))
    }

    /// The latest state published on one subject, if any (a replica reads the primary's
    /// [`FeedSubject::Config`] with it before following).
    ///
    /// # Errors
    /// [`QueueError::Transport`].
    pub fn latest(&self, about: &FeedSubject) -> Result<Option<Vec<u8>>, QueueError> {
        Ok(self.last_message(about)?.map(|m| m.payload.to_vec()))
    }

    /// The sequence of the latest message on one subject, if any: a reader holding an older
    /// one knows a newer state (or a tombstone) of that entity follows in the feed.
    ///
    /// # Errors
    /// [`QueueError::Transport`].
    pub fn latest_seq(&self, about: &FeedSubject) -> Result<Option<u64>, QueueError> {
        Ok(self.last_message(about)?.map(|m| m.sequence))
    }

    fn last_message(
        &self,
        about: &FeedSubject,
    ) -> Result<Option<jetstream::message::StreamMessage>, QueueError> {
        let subject = self.subject(about);
        match self.run(self.inner.stream.get_last_raw_message_by_subject(&subject)) {
            Ok(m) => Ok(Some(m)),
            Err(e) if e.kind() == jetstream::stream::LastRawMessageErrorKind::NoMessageFound => {
                Ok(None)
            }
            Err(e) => Err(QueueError::Transport(format!("reading the feed's {subject}: {e}"))),
        }
    }

    /// Up to `max` messages after sequence `after`, in stream order, waiting up to `wait` for
    /// the first. Consecutive calls continue one ordered consumer; a call with another
    /// `after` starts a new one there.
    ///
    /// # Errors
    /// [`QueueError::Transport`]; the next call starts over from its `after`.
    pub fn read(
        &self,
        after: u64,
        max: usize,
        wait: Duration,
    ) -> Result<Vec<FeedEntry>, QueueError> {
        let mut reader = self.inner.reader.lock().unwrap_or_else(|e| e.into_inner());
        if reader.as_ref().is_none_or(|(at, _)| *at != after) {
            *reader = None;
            let deliver_policy = match after {
                0 => DeliverPolicy::All,
                s => DeliverPolicy::ByStartSequence { start_sequence: s + 1 },
            };
            let cfg = pull::OrderedConfig {
                filter_subject: self.inner.opts.feed_subject(">"),
                deliver_policy,
                ..Default::default()
            };
            let messages = self
                .run(async {
                    let c =
                        self.inner.stream.create_consumer(cfg).await.map_err(|e| e.to_string())?;
                    c.messages().await.map_err(|e| e.to_string())
                })
                .map_err(|e| QueueError::Transport(format!("opening the feed: {e}")))?;
            *reader = Some((after, messages));
        }
        let Some((at, messages)) = reader.as_mut() else { unreachable!("opened above") };
        let start = Instant::now();
        let mut out = Vec::new();
        while out.len() < max {
            let budget =
                if out.is_empty() { wait.saturating_sub(start.elapsed()) } else { NEXT_WAIT };
            let next = self.run(async { tokio::time::timeout(budget, messages.next()).await });
            let m = match next {
                Err(_elapsed) => break,
                Ok(None) => {
                    *reader = None;
                    return Err(QueueError::Transport("the feed consumer ended".into()));
                }
                Ok(Some(Err(e))) => {
                    *reader = None;
                    return Err(QueueError::Transport(format!("reading the feed: {e}")));
                }
                Ok(Some(Ok(m))) => m,
            };
            let info = m.info().map_err(|e| QueueError::Transport(format!("feed message: {e}")))?;
            let (seq, behind) = (info.stream_sequence, info.pending);
            *at = seq;
            let Some(subject) = self.parse_subject(m.subject.as_str()) else {
                tracing::warn!(subject = %m.subject, "a feed message on an unknown subject skipped");
                continue;
            };
            let header = |name: &str| {
                m.headers.as_ref().and_then(|h| h.get(name)).map(|v| v.as_str().to_owned())
            };
            let published_ms = header(PUBLISHED_MS).and_then(|v| v.parse().ok()).unwrap_or(0);
            let mesh_len = header(MESH_LEN).and_then(|v| v.parse::<usize>().ok());
            let mut mesh = None;
            let state = if header(DELETED).is_some() {
                None
            } else if let Some(n) = mesh_len.filter(|&n| n <= m.payload.len()) {
                mesh = Some(m.payload[..n].to_vec());
                Some(m.payload[n..].to_vec())
            } else if let Some(object) = header(OBJECT) {
                let got = self.run(async {
                    let mut o = self.inner.meshes.get(object.as_str()).await.ok()?;
                    let mut buf = Vec::with_capacity(o.info.size);
                    o.read_to_end(&mut buf).await.ok()?;
                    Some(buf)
                });
                match got {
                    Some(b) => Some(b),
                    // Replaced by a later state of the same entity, which follows.
                    None => continue,
                }
            } else {
                Some(m.payload.to_vec())
            };
            out.push(FeedEntry { seq, subject, state, mesh, published_ms, behind });
        }
        Ok(out)
    }
}
