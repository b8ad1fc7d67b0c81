//! Recording what a robot publishes: a subscriber on every data key of the
//! robot hands each sample to a writer thread, so JSON encoding and disk
//! writes never run on zenoh's callback thread.

use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::thread::JoinHandle;

use rpf_proto::Keys;

use crate::mcap_recording::{RecordingError, RecordingWriter};

/// What a finished recording holds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RecorderReport {
    /// Messages written.
    pub messages: u64,
    /// Samples on the robot's keys that were not rpf envelopes (or had no JSON
    /// form): counted and left out, each logged with its key.
    pub skipped: u64,
}

/// (key, envelope, arrival ns) on their way to the writer thread.
type Arrival = (String, Vec<u8>, u64);

/// A running recording of one robot's topics.
pub struct Recorder {
    subscriber: zenoh::pubsub::Subscriber<()>,
    /// Taken at `finish`: the writer ends once the last sender is gone,
    /// whenever zenoh drops the callback.
    sender: Arc<Mutex<Option<mpsc::Sender<Arrival>>>>,
    received: Arc<AtomicU64>,
    writer: JoinHandle<Result<RecorderReport, RecordingError>>,
}

impl Recorder {
    /// Starts recording every rpf message of `keys`' robot into `path`. Once this
    /// returns, the subscription is declared.
    pub async fn start(session: &zenoh::Session, keys: &Keys, path: &Path) -> Result<Recorder, RecordingError> {
        let mut file = RecordingWriter::create(path)?;
        let (tx, rx) = mpsc::channel::<Arrival>();
        let writer = std::thread::Builder::new()
            .name("recorder".into())
            .spawn(move || {
                let mut skipped = 0;
                for (key, bytes, at) in rx {
                    match file.write(&key, &bytes, at) {
                        Ok(()) => {}
                        Err(e @ RecordingError::Message { .. }) => {
                            skipped += 1;
                            tracing::warn!(error = %e, "not recorded");
                        }
                        Err(e) => return Err(e),
                    }
                }
                let messages = file.finish()?;
                Ok(RecorderReport { messages, skipped })
            })
            .map_err(|source| RecordingError::Io { path: path.to_path_buf(), source })?;
        let sender = Arc::new(Mutex::new(Some(tx)));
        let received = Arc::new(AtomicU64::new(0));
        let count = received.clone();
        let to_writer = sender.clone();
        let topics = keys.clone();
        let subscriber = session
            .declare_subscriber(keys.all_topics())
            .callback(move |sample| {
                let key = sample.key_expr().as_str();
                // Stats are answers to queries, never published; liveliness is not data.
                if topics.parse_topic(key).is_none() {
                    return;
                }
                if let Some(tx) = &*to_writer.lock().expect("recorder lock") {
                    let _ = tx.send((key.to_string(), sample.payload().to_bytes().into_owned(), rpf_proto::now_ns()));
                    count.fetch_add(1, Ordering::Relaxed);
                }
            })
            .await
            .map_err(|e| RecordingError::Io {
                path: path.to_path_buf(),
                source: std::io::Error::other(format!("subscribing to {}: {e}", keys.all_topics())),
            })?;
        Ok(Recorder { subscriber, sender, received, writer })
    }

    /// Samples received so far (written, or on their way to the file).
    pub fn received(&self) -> u64 {
        self.received.load(Ordering::Relaxed)
    }

    /// Stops the subscription, writes what is queued and the file's summary.
    pub async fn finish(self) -> Result<RecorderReport, RecordingError> {
        let _ = self.subscriber.undeclare().await;
        self.sender.lock().expect("recorder lock").take();
        let writer = self.writer;
        tokio::task::spawn_blocking(move || writer.join().expect("recorder thread panicked")).await.expect("recorder join task")
    }
}
