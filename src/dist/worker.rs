//! The worker's two ends: [`WorkSource`] takes frames from the work queue
//! (the `worker-source` operator), [`ResultPublisher`] hands processed
//! frames to the collector (the `result-sink` operator).

use std::time::{Duration, Instant};

use zenoh::bytes::Encoding;
use zenoh::qos::CongestionControl;
use zenoh::Wait;

use super::codec::{self, EncodeOptions};
use super::{payload_text, Keys, EDGE_FRAME_SCHEMA};
use crate::error::{Error, Result};
use crate::frame::Frame;
use crate::runtime::{Sink, Source, StopHandle};

/// A work query's timeout; the dispatcher answers within its hold time (0.5 s).
const QUERY_TIMEOUT: Duration = Duration::from_secs(10);

/// Frames pulled from a job's work queue, one query per frame.
pub struct WorkSource {
    session: zenoh::Session,
    _token: zenoh::liveliness::LivelinessToken,
    keys: Keys,
    id: String,
    served: bool,
    collector_seen: bool,
    frames: u64,
}

impl WorkSource {
    /// Join the job under `keys`: declare this worker's liveliness token.
    pub fn open(session: zenoh::Session, keys: Keys) -> Result<Self> {
        let id = session.zid().to_string();
        let token = session
            .liveliness()
            .declare_token(keys.worker(&id))
            .wait()
            .map_err(|e| Error::msg(format!("worker: cannot declare its token '{}': {e}", keys.worker(&id))))?;
        tracing::info!("worker {id}: joining job '{}'", keys.root());
        Ok(Self {
            session,
            _token: token,
            keys,
            id,
            served: false,
            collector_seen: false,
            frames: 0,
        })
    }

    /// Whether this worker's own session sees the collector's token: a worker
    /// that cannot reach the collector must not take work, for its results
    /// would go nowhere and the collector could not watch it die.
    fn sees_collector(&self) -> bool {
        self.session
            .liveliness()
            .get(self.keys.collector())
            .timeout(Duration::from_millis(500))
            .wait()
            .is_ok_and(|replies| replies.recv().is_ok_and(|r| r.result().is_ok()))
    }

    /// This worker's id (its Zenoh session id, the last part of its token key).
    pub fn id(&self) -> &str {
        &self.id
    }
}

enum Answer {
    Frame(Box<Frame>),
    Idle,
    End,
    NoQueue,
}

impl WorkSource {
    fn ask(&mut self) -> Result<Answer> {
        let selector = format!("{}?worker={}", self.keys.work(), self.id);
        let replies = self
            .session
            .get(&selector)
            .timeout(QUERY_TIMEOUT)
            .wait()
            .map_err(|e| Error::msg(format!("worker: query '{selector}': {e}")))?;
        let mut answer = Answer::NoQueue;
        while let Ok(reply) = replies.recv() {
            let sample = match reply.result() {
                Ok(sample) => sample,
                Err(e) => {
                    let why = payload_text(e.payload());
                    return Err(Error::msg(format!(
                        "worker: the work queue answered with an error: {why}"
                    )));
                }
            };
            answer = if *sample.encoding() == Encoding::TEXT_PLAIN {
                match sample.payload().try_to_string().as_deref() {
                    Ok("end") => Answer::End,
                    _ => Answer::Idle,
                }
            } else {
                let frame = codec::decode(&sample.payload().to_bytes())
                    .map_err(|e| Error::Decode(format!("work queue '{}': {e}", self.keys.work())))?;
                Answer::Frame(Box::new(frame))
            };
        }
        Ok(answer)
    }
}

impl Source for WorkSource {
    fn next(&mut self, stop: &StopHandle) -> Result<Option<Frame>> {
        let mut waiting_since: Option<Instant> = None;
        loop {
            if stop.is_stopped() {
                return Ok(None);
            }
            if !self.collector_seen {
                self.collector_seen = self.sees_collector();
                if !self.collector_seen {
                    let since = *waiting_since.get_or_insert_with(Instant::now);
                    if since.elapsed() >= Duration::from_secs(5) {
                        tracing::info!(
                            "worker {}: waiting to reach the collector ('{}')",
                            self.id,
                            self.keys.collector()
                        );
                        waiting_since = Some(Instant::now());
                    }
                    std::thread::sleep(Duration::from_millis(100));
                    continue;
                }
                waiting_since = None;
            }
            match self.ask()? {
                Answer::Frame(frame) => {
                    self.served = true;
                    self.frames += 1;
                    return Ok(Some(*frame));
                }
                Answer::Idle => {}
                Answer::End => return Ok(None),
                // Before the first frame, the dispatcher may not be up yet; after
                // it, a queue that is gone has ended (it stays until every frame
                // is written).
                Answer::NoQueue if self.served => {
                    tracing::info!("worker {}: the work queue is gone; ending", self.id);
                    return Ok(None);
                }
                Answer::NoQueue => {
                    let since = *waiting_since.get_or_insert_with(Instant::now);
                    if since.elapsed() >= Duration::from_secs(5) {
                        tracing::info!("worker {}: waiting for a work queue at '{}'", self.id, self.keys.work());
                        waiting_since = Some(Instant::now());
                    }
                    std::thread::sleep(Duration::from_millis(100));
                }
            }
        }
    }

    fn finish(&mut self) -> Result<()> {
        tracing::info!("worker {}: {} frames taken", self.id, self.frames);
        Ok(())
    }
}

/// Processed frames published to the job's collector.
pub struct ResultPublisher {
    _session: zenoh::Session,
    publisher: zenoh::pubsub::Publisher<'static>,
    keys: Keys,
    options: EncodeOptions,
}

/// How long a result waits for a collector to subscribe before it is an error.
const COLLECTOR_WAIT: Duration = Duration::from_secs(60);

impl ResultPublisher {
    /// Publish to the job under `keys`, blocking rather than dropping under
    /// congestion (a dropped result would cost a whole frame processed again).
    pub fn open(session: zenoh::Session, keys: Keys, options: EncodeOptions) -> Result<Self> {
        let publisher = session
            .declare_publisher(keys.results())
            .congestion_control(CongestionControl::Block)
            .encoding(Encoding::APPLICATION_PROTOBUF.with_schema(EDGE_FRAME_SCHEMA))
            .wait()
            .map_err(|e| Error::msg(format!("worker: cannot publish on '{}': {e}", keys.results())))?;
        Ok(Self {
            _session: session,
            publisher,
            keys,
            options,
        })
    }

    /// Wait until the collector's subscription is known here: a put with no
    /// matching subscriber is dropped at the publisher.
    fn wait_for_collector(&self) -> Result<()> {
        let start = Instant::now();
        loop {
            let matching = self
                .publisher
                .matching_status()
                .wait()
                .map(|m| m.matching())
                .unwrap_or(false);
            if matching {
                return Ok(());
            }
            if start.elapsed() >= COLLECTOR_WAIT {
                return Err(Error::msg(format!(
                    "worker: no collector subscribed to '{}' within {COLLECTOR_WAIT:?}",
                    self.keys.results()
                )));
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Sink for ResultPublisher {
    fn write(&mut self, frame: &Frame) -> Result<()> {
        let ticket = frame.edge_ticket.unwrap_or(frame.seq);
        let payload = codec::encode(frame, ticket, self.options);
        self.wait_for_collector()?;
        self.publisher
            .put(payload)
            .wait()
            .map_err(|e| Error::msg(format!("worker: put on '{}': {e}", self.keys.results())))
    }

    fn finish(&mut self) -> Result<()> {
        Ok(())
    }
}
