//! Typed publishers and subscribers: encode/decode through the envelope,
//! apply the topic's QoS, and count everything in the service's stats.

use std::collections::VecDeque;
use std::marker::PhantomData;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use zenoh::handlers::{FifoChannel, FifoChannelHandler, RingChannel, RingChannelHandler};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::sample::Sample;
use zenoh::Wait;

use crate::envelope::{self, DecodeError, Header, Message};
use crate::messages::Direction;
use crate::stats::{StatsRegistry, TopicCounters};
use crate::topics::{Qos, Topic};
use crate::Keys;

#[derive(Debug, thiserror::Error)]
pub enum PubSubError {
    #[error("topic {key}")]
    Zenoh {
        key: String,
        #[source]
        source: zenoh::Error,
    },
    #[error("topic {key}: {source}")]
    Encode { key: String, source: envelope::EncodeError },
    #[error("topic {key}: subscriber closed")]
    Closed { key: String },
}

fn zerr(key: &str, source: zenoh::Error) -> PubSubError {
    PubSubError::Zenoh { key: key.to_string(), source }
}

/// A publisher of one topic's messages.
pub struct Publisher<M: Message> {
    inner: zenoh::pubsub::Publisher<'static>,
    key: String,
    producer: u64,
    next_seq: AtomicU64,
    counters: Arc<TopicCounters>,
    /// Latched topics: the last message, answered to queries of late joiners.
    latest: Option<Arc<Mutex<Option<Vec<u8>>>>>,
    _latch: Option<zenoh::query::Queryable<()>>,
    _message: PhantomData<fn(M)>,
}

impl<M: Message> Publisher<M> {
    /// Declares a publisher with the topic's own QoS.
    pub async fn declare(session: &zenoh::Session, keys: &Keys, topic: Topic<M>, stats: &StatsRegistry) -> Result<Self, PubSubError> {
        Self::declare_with_qos(session, keys, topic, topic.qos, stats).await
    }

    /// Declares a publisher with an explicit QoS (e.g. a camera that paces itself
    /// by its subscribers publishes frames `Reliable`).
    pub async fn declare_with_qos(session: &zenoh::Session, keys: &Keys, topic: Topic<M>, qos: Qos, stats: &StatsRegistry) -> Result<Self, PubSubError> {
        let key = topic.key(keys);
        let builder = session.declare_publisher(key.clone());
        let builder = match qos {
            Qos::Realtime => builder.congestion_control(CongestionControl::Drop).priority(Priority::DataHigh).express(true),
            Qos::Reliable | Qos::Latched => builder.congestion_control(CongestionControl::Block).priority(Priority::Background),
            Qos::Acknowledged => builder.congestion_control(CongestionControl::Drop).priority(Priority::Background),
        };
        let inner = builder.await.map_err(|e| zerr(&key, e))?;
        let (latest, latch) = if qos == Qos::Latched {
            let latest: Arc<Mutex<Option<Vec<u8>>>> = Arc::default();
            let for_queries = latest.clone();
            let reply_key = key.clone();
            let queryable = session
                .declare_queryable(key.clone())
                .callback(move |query| {
                    let last = for_queries.lock().expect("latch lock").clone();
                    if let Some(bytes) = last {
                        if let Err(e) = query.reply(reply_key.clone(), bytes).wait() {
                            tracing::warn!(key = %reply_key, error = %e, "could not answer a latched query");
                        }
                    }
                })
                .await
                .map_err(|e| zerr(&key, e))?;
            (Some(latest), Some(queryable))
        } else {
            (None, None)
        };
        Ok(Publisher {
            counters: stats.topic(&key, Direction::Out),
            inner,
            key,
            producer: stats.instance,
            next_seq: AtomicU64::new(0),
            latest,
            _latch: latch,
            _message: PhantomData,
        })
    }

    pub fn key(&self) -> &str {
        &self.key
    }

    /// The producer id its envelopes carry: by default the process's instance;
    /// a chain of messages that outlives the process keeps its own (reid's
    /// samples, continued from its journal after a restart).
    pub fn with_producer(mut self, producer: u64) -> Self {
        self.producer = producer;
        self
    }

    pub fn counters(&self) -> &TopicCounters {
        &self.counters
    }

    /// Publishes with the next sequence number of this publisher; returns it.
    pub async fn put(&self, msg: &M, capture_ns: u64) -> Result<u64, PubSubError> {
        let seq = self.next_seq.fetch_add(1, Ordering::Relaxed);
        self.put_with_seq(msg, seq, capture_ns).await?;
        Ok(seq)
    }

    /// Publishes with a sequence number the caller owns (a frame's seq).
    pub async fn put_with_seq(&self, msg: &M, seq: u64, capture_ns: u64) -> Result<(), PubSubError> {
        let bytes = envelope::encode(msg, self.producer, seq, capture_ns).map_err(|source| PubSubError::Encode { key: self.key.clone(), source })?;
        let len = bytes.len();
        if let Some(latest) = &self.latest {
            *latest.lock().expect("latch lock") = Some(bytes.clone());
        }
        self.inner.put(bytes).await.map_err(|e| zerr(&self.key, e))?;
        self.counters.count_message(len);
        Ok(())
    }

    /// Whether any subscriber currently matches this publisher.
    pub async fn has_subscribers(&self) -> Result<bool, PubSubError> {
        Ok(self.inner.matching_status().await.map_err(|e| zerr(&self.key, e))?.matching())
    }

    /// Waits until a subscriber matches, or `timeout` passes; returns whether one did.
    pub async fn wait_for_subscribers(&self, timeout: Duration) -> Result<bool, PubSubError> {
        let deadline = tokio::time::Instant::now() + timeout;
        loop {
            if self.has_subscribers().await? {
                return Ok(true);
            }
            if tokio::time::Instant::now() >= deadline {
                return Ok(false);
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }
}

/// Asks a latched topic's publisher for its latest message (after it restarted,
/// or a link came back); `None` when nobody answers within `timeout`.
/// Malformed replies are counted in `counters` and skipped.
pub async fn query_latest<M: Message>(
    session: &zenoh::Session,
    key: &str,
    timeout: Duration,
    counters: &TopicCounters,
) -> Result<Option<Received<M>>, PubSubError> {
    let replies = session.get(key.to_string()).timeout(timeout).await.map_err(|e| zerr(key, e))?;
    let mut newest = None;
    while let Ok(reply) = replies.recv_async().await {
        let Ok(sample) = reply.result() else { continue };
        let bytes = sample.payload().to_bytes();
        match envelope::decode::<M>(&bytes) {
            Ok((header, msg)) => {
                counters.count_message(bytes.len());
                newest = Some(Received { header, msg, bytes: bytes.len() });
            }
            Err(e) => {
                counters.count_decode_error();
                tracing::warn!(%key, error = %e, "dropped a malformed latched reply");
            }
        }
    }
    Ok(newest)
}

/// How a subscriber buffers messages it has not taken yet.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Delivery {
    /// Keep only the newest `n` (1 for the low-latency path); older ones are dropped.
    KeepNewest(usize),
    /// Keep everything, up to `n` buffered; when full, zenoh waits for the
    /// subscriber (back-pressure on blocking publishers) instead of dropping.
    All(usize),
}

enum Inner {
    Ring(zenoh::pubsub::Subscriber<RingChannelHandler<Sample>>),
    Fifo(zenoh::pubsub::Subscriber<FifoChannelHandler<Sample>>),
}

/// One decoded message and where it came from.
#[derive(Debug, Clone)]
pub struct Received<M> {
    pub header: Header,
    pub msg: M,
    pub bytes: usize,
}

/// A subscriber of one topic's messages. Malformed messages are counted,
/// logged and skipped; they never reach the caller or stop the subscriber.
pub struct Subscriber<M: Message> {
    inner: Inner,
    key: String,
    counters: Arc<TopicCounters>,
    /// Replies of the initial query on latched topics, delivered first.
    initial: Mutex<VecDeque<Vec<u8>>>,
    _message: PhantomData<fn() -> M>,
}

impl<M: Message> Subscriber<M> {
    pub async fn declare(session: &zenoh::Session, keys: &Keys, topic: Topic<M>, delivery: Delivery, stats: &StatsRegistry) -> Result<Self, PubSubError> {
        Self::declare_key(session, &topic.key(keys), topic.qos, delivery, stats).await
    }

    /// As [`Subscriber::declare`], on an explicit key (which may be a wildcard).
    pub async fn declare_key(session: &zenoh::Session, key: &str, qos: Qos, delivery: Delivery, stats: &StatsRegistry) -> Result<Self, PubSubError> {
        let declare = session.declare_subscriber(key.to_string());
        let inner = match delivery {
            Delivery::KeepNewest(n) => Inner::Ring(declare.with(RingChannel::new(n.max(1))).await.map_err(|e| zerr(key, e))?),
            Delivery::All(n) => Inner::Fifo(declare.with(FifoChannel::new(n.max(1))).await.map_err(|e| zerr(key, e))?),
        };
        let mut initial = VecDeque::new();
        if qos == Qos::Latched {
            let replies = session.get(key.to_string()).timeout(Duration::from_secs(2)).await.map_err(|e| zerr(key, e))?;
            while let Ok(reply) = replies.recv_async().await {
                if let Ok(sample) = reply.result() {
                    initial.push_back(sample.payload().to_bytes().into_owned());
                }
            }
        }
        Ok(Subscriber { inner, key: key.to_string(), counters: stats.topic(key, Direction::In), initial: Mutex::new(initial), _message: PhantomData })
    }

    pub fn key(&self) -> &str {
        &self.key
    }

    pub fn counters(&self) -> &TopicCounters {
        &self.counters
    }

    pub fn counters_arc(&self) -> Arc<TopicCounters> {
        self.counters.clone()
    }

    async fn next_raw(&self) -> Result<Vec<u8>, PubSubError> {
        if let Some(b) = self.initial.lock().expect("initial lock").pop_front() {
            return Ok(b);
        }
        let sample = match &self.inner {
            Inner::Ring(h) => h.recv_async().await.ok(),
            Inner::Fifo(h) => h.recv_async().await.ok(),
        };
        let sample = sample.ok_or_else(|| PubSubError::Closed { key: self.key.clone() })?;
        Ok(sample.payload().to_bytes().into_owned())
    }

    /// Decodes one payload, counting it either way.
    fn accept(&self, bytes: &[u8]) -> Result<Received<M>, DecodeError> {
        match envelope::decode::<M>(bytes) {
            Ok((header, msg)) => {
                self.counters.count_message(bytes.len());
                Ok(Received { header, msg, bytes: bytes.len() })
            }
            Err(e) => {
                self.counters.count_decode_error();
                tracing::warn!(key = %self.key, bytes = bytes.len(), error = %e, "dropped a malformed message");
                Err(e)
            }
        }
    }

    /// The next well-formed message.
    pub async fn recv(&self) -> Result<Received<M>, PubSubError> {
        loop {
            let bytes = self.next_raw().await?;
            if let Ok(r) = self.accept(&bytes) {
                return Ok(r);
            }
        }
    }

    /// The next well-formed message if one is already waiting (never waits).
    pub fn try_recv(&self) -> Option<Received<M>> {
        loop {
            let initial = self.initial.lock().expect("initial lock").pop_front();
            let bytes = match initial {
                Some(b) => b,
                None => {
                    let sample = match &self.inner {
                        Inner::Ring(h) => h.try_recv().ok().flatten(),
                        Inner::Fifo(h) => h.try_recv().ok().flatten(),
                    }?;
                    sample.payload().to_bytes().into_owned()
                }
            };
            if let Ok(r) = self.accept(&bytes) {
                return Some(r);
            }
        }
    }

    /// The next well-formed message, or `None` after `timeout`.
    pub async fn recv_timeout(&self, timeout: Duration) -> Result<Option<Received<M>>, PubSubError> {
        match tokio::time::timeout(timeout, self.recv()).await {
            Ok(r) => r.map(Some),
            Err(_) => Ok(None),
        }
    }

    /// Stops receiving.
    pub async fn undeclare(self) -> Result<(), PubSubError> {
        match self.inner {
            Inner::Ring(s) => s.undeclare().await,
            Inner::Fifo(s) => s.undeclare().await,
        }
        .map_err(|e| zerr(&self.key, e))
    }
}
