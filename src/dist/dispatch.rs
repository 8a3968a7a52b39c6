//! The dispatcher: the sink end of a work edge (the `work-queue` operator).
//!
//! Frames wait in a bounded window until the collector reports them written;
//! workers long-poll `J/work` and each query is answered with the next frame
//! due, `idle` after a short hold, or `end` once every frame is written.

use std::collections::{BTreeMap, VecDeque};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use zenoh::bytes::{Encoding, ZBytes};
use zenoh::query::Query;
use zenoh::sample::SampleKind;
use zenoh::Wait;

use super::codec::{self, EncodeOptions};
use super::{parse_tickets, payload_text, Keys, Status, EDGE_FRAME_SCHEMA};
use crate::error::{Error, Result};
use crate::frame::Frame;
use crate::runtime::Sink;

/// How long a work query is held when there is nothing to hand out. Well
/// below the workers' query timeout, so a late reply never meets a closed query.
const HOLD: Duration = Duration::from_millis(500);

/// How long the dispatcher waits for an absent collector to come back (a
/// restarted collector resumes at the watermark) before it gives up.
const COLLECTOR_GRACE: Duration = Duration::from_secs(60);

/// How often held queries are looked at.
const TICK: Duration = Duration::from_millis(50);

#[derive(Default)]
struct State {
    /// Frames not yet confirmed written, by ticket.
    retained: BTreeMap<u64, ZBytes>,
    /// Tickets waiting for a worker, in the order they are handed out.
    pending: VecDeque<u64>,
    /// Work queries waiting for a frame, oldest first.
    waiting: VecDeque<(Query, Instant)>,
    next_ticket: u64,
    finished: bool,
    written: u64,
    /// Since when no collector is present (`None` while one is; the start of
    /// the run before the first one).
    collector_absent_since: Option<Instant>,
    handed_out: u64,
    requeued: u64,
}

impl State {
    fn all_written(&self) -> bool {
        self.finished && self.written >= self.next_ticket
    }

    fn collector_present(&self) -> bool {
        self.collector_absent_since.is_none()
    }

    /// No collector for longer than the grace period: nothing more can be confirmed.
    fn collector_lost(&self) -> bool {
        self.collector_absent_since
            .is_some_and(|t| t.elapsed() >= COLLECTOR_GRACE)
    }
}

struct Shared {
    state: Mutex<State>,
    changed: Condvar,
    keys: Keys,
    session: zenoh::Session,
    /// Replies and puts sent from inside a Zenoh callback (tests only; must stay 0).
    #[cfg(test)]
    sent_from_callbacks: std::sync::atomic::AtomicU64,
}

enum Answer {
    Frame { query: Query, ticket: u64, payload: ZBytes },
    Control(Query, &'static str),
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
    }

    /// Pair held queries with due frames; answer queries held too long.
    /// Replies are sent outside the lock.
    fn serve(&self) {
        let mut answers = Vec::new();
        {
            let mut s = self.lock();
            while s.collector_present() && !s.waiting.is_empty() && !s.pending.is_empty() {
                let (query, _) = s.waiting.pop_front().expect("non-empty");
                let ticket = s.pending.pop_front().expect("non-empty");
                let Some(payload) = s.retained.get(&ticket).cloned() else {
                    s.waiting.push_front((query, Instant::now()));
                    continue;
                };
                s.handed_out += 1;
                answers.push(Answer::Frame { query, ticket, payload });
            }
            let done = s.all_written();
            let now = Instant::now();
            while s.waiting.front().is_some_and(|(_, since)| done || now - *since >= HOLD) {
                let (query, _) = s.waiting.pop_front().expect("non-empty");
                answers.push(Answer::Control(query, if done { "end" } else { "idle" }));
            }
        }
        for answer in answers {
            self.answer(answer);
        }
    }

    fn answer(&self, answer: Answer) {
        self.sent_reply();
        let work = self.keys.work();
        let sent = match answer {
            Answer::Frame { query, ticket, payload } => {
                let worker = query.parameters().get("worker").unwrap_or("?").to_string();
                // The collector learns the assignment before the worker can deliver the frame.
                let notice = self
                    .session
                    .put(self.keys.assigned(), format!("{ticket} {worker}"))
                    .wait();
                if let Err(e) = notice {
                    tracing::warn!("dispatcher: cannot publish the assignment of ticket {ticket}: {e}");
                }
                query
                    .reply(&work, payload)
                    .encoding(Encoding::APPLICATION_PROTOBUF.with_schema(EDGE_FRAME_SCHEMA))
                    .wait()
            }
            Answer::Control(query, word) => query.reply(&work, word).encoding(Encoding::TEXT_PLAIN).wait(),
        };
        if let Err(e) = sent {
            // The worker is gone; its ticket is recovered through the collector.
            tracing::debug!("dispatcher: reply on {work} not sent: {e}");
        }
    }

    /// Queue `tickets` again, ahead of new work, when they are still retained
    /// and not already waiting. Returns how many were queued.
    fn requeue(&self, tickets: &[u64]) -> usize {
        let mut s = self.lock();
        let mut queued = 0;
        for &t in tickets.iter().rev() {
            if s.retained.contains_key(&t) && !s.pending.contains(&t) {
                s.pending.push_front(t);
                queued += 1;
            }
        }
        s.requeued += queued as u64;
        queued
    }

    fn mark_written(&self, watermark: u64) {
        let mut s = self.lock();
        if watermark > s.written {
            s.written = watermark;
            s.retained = s.retained.split_off(&watermark);
            s.pending.retain(|t| *t >= watermark);
        }
        drop(s);
        self.changed.notify_all();
    }

    /// Wait up to `timeout` for a change of state.
    fn wait_changed<'a>(&self, s: MutexGuard<'a, State>, timeout: Duration) -> MutexGuard<'a, State> {
        self.changed
            .wait_timeout(s, timeout)
            .map_or_else(|poisoned| poisoned.into_inner().0, |(guard, _)| guard)
    }

    fn status(&self) -> Status {
        let s = self.lock();
        Status {
            tickets: s.next_ticket,
            finished: s.finished,
            written: s.written,
        }
    }
}

/// What a Zenoh callback hands to the dispatcher's own thread. Callbacks run
/// on Zenoh's receive threads, so they only enqueue: replies of ~9 MB and
/// puts sent from there would hold up every other message of the session.
enum Event {
    /// A worker asks for work.
    Work(Query),
    /// The collector asks for tickets again.
    Redo(Query),
    /// The collector asks for the status.
    Status(Query),
    /// The collector's watermark.
    Written(u64),
    /// The collector's token appeared (true) or went away.
    Collector(bool),
}

impl Shared {
    /// Act on one event from a callback, on the dispatcher's thread.
    fn handle(&self, event: Event) {
        match event {
            Event::Work(query) => self.lock().waiting.push_back((query, Instant::now())),
            Event::Redo(query) => {
                let text = query.payload().map(payload_text).unwrap_or_default();
                let tickets = parse_tickets(&text);
                let queued = self.requeue(&tickets);
                tracing::info!("dispatcher: collector asked again for tickets {tickets:?}; {queued} queued");
                self.sent_reply();
                let _ = query.reply(self.keys.redo(), queued.to_string()).wait();
            }
            Event::Status(query) => {
                let json = serde_json::to_string(&self.status()).expect("status serialises");
                self.sent_reply();
                let _ = query
                    .reply(self.keys.status(), json)
                    .encoding(Encoding::APPLICATION_JSON)
                    .wait();
            }
            Event::Written(watermark) => self.mark_written(watermark),
            Event::Collector(present) => {
                let mut s = self.lock();
                s.collector_absent_since = (!present).then(Instant::now);
                if present {
                    tracing::info!("dispatcher: collector present");
                } else if !s.all_written() {
                    tracing::warn!("dispatcher: collector gone; holding work until one is back");
                }
                drop(s);
                self.changed.notify_all();
            }
        }
    }

    /// Where replies and puts are sent from; the tests check it is never a Zenoh callback.
    fn sent_reply(&self) {
        #[cfg(test)]
        if IN_CALLBACK.with(std::cell::Cell::get) {
            self.sent_from_callbacks.fetch_add(1, Ordering::Relaxed);
        }
    }
}

#[cfg(test)]
thread_local! {
    /// Set while a Zenoh callback of the dispatcher runs (tests only).
    static IN_CALLBACK: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Run a callback's body, marked as such for the tests.
fn in_callback(f: impl FnOnce()) {
    #[cfg(test)]
    IN_CALLBACK.with(|c| c.set(true));
    f();
    #[cfg(test)]
    IN_CALLBACK.with(|c| c.set(false));
}

/// Options of [`WorkQueue`].
#[derive(Debug, Clone, Copy)]
pub struct WorkQueueOptions {
    /// Frames held at most (handed out or not) before the source is made to wait.
    pub window: usize,
    /// How long `finish` waits for the collector to confirm every frame.
    pub drain_timeout: Duration,
    /// What the frames carry.
    pub encode: EncodeOptions,
}

/// The sink end of a work edge.
pub struct WorkQueue {
    shared: Arc<Shared>,
    options: WorkQueueOptions,
    _declarations: Declarations,
    ticker: Option<JoinHandle<()>>,
    ticker_stop: Arc<AtomicBool>,
}

struct Declarations {
    _queryables: Vec<zenoh::query::Queryable<()>>,
    _written: zenoh::pubsub::Subscriber<()>,
    _collector: zenoh::pubsub::Subscriber<()>,
}

fn declare_err(key: &str, e: impl std::fmt::Display) -> Error {
    Error::msg(format!("dispatcher: cannot declare on '{key}': {e}"))
}

impl WorkQueue {
    /// Serve the job under `keys` on `session`.
    pub fn open(session: zenoh::Session, keys: Keys, options: WorkQueueOptions) -> Result<Self> {
        let shared = Arc::new(Shared {
            state: Mutex::new(State {
                collector_absent_since: Some(Instant::now()),
                ..State::default()
            }),
            changed: Condvar::new(),
            keys: keys.clone(),
            session: session.clone(),
            #[cfg(test)]
            sent_from_callbacks: Default::default(),
        });
        // Unbounded: at most one query per worker and a few control messages wait here.
        let (events, inbox) = crossbeam_channel::unbounded::<Event>();
        let queryable = |key: String, event: fn(Query) -> Event| {
            let events = events.clone();
            session
                .declare_queryable(&key)
                .callback(move |query| {
                    in_callback(|| {
                        let _ = events.send(event(query));
                    })
                })
                .wait()
                .map_err(|e| declare_err(&key, e))
        };
        let work = queryable(keys.work(), Event::Work)?;
        let redo = queryable(keys.redo(), Event::Redo)?;
        let status = queryable(keys.status(), Event::Status)?;
        let on_written = events.clone();
        let written = session
            .declare_subscriber(keys.written())
            .callback(move |sample| {
                in_callback(|| {
                    if let Ok(watermark) = payload_text(sample.payload()).trim().parse() {
                        let _ = on_written.send(Event::Written(watermark));
                    }
                })
            })
            .wait()
            .map_err(|e| declare_err(&keys.written(), e))?;
        let on_collector = events;
        let collector = session
            .liveliness()
            .declare_subscriber(keys.collector())
            .history(true)
            .callback(move |sample| {
                in_callback(|| {
                    let _ = on_collector.send(Event::Collector(sample.kind() == SampleKind::Put));
                })
            })
            .wait()
            .map_err(|e| declare_err(&keys.collector(), e))?;

        // The dispatcher's own thread: events from the callbacks, then replies to
        // held queries; it also looks at held queries every tick.
        let ticker_stop = Arc::new(AtomicBool::new(false));
        let ticker = {
            let shared = shared.clone();
            let stop = ticker_stop.clone();
            std::thread::Builder::new()
                .name("dispatcher".into())
                .spawn(move || {
                    while !stop.load(Ordering::Relaxed) {
                        if let Ok(event) = inbox.recv_timeout(TICK) {
                            shared.handle(event);
                            while let Ok(event) = inbox.try_recv() {
                                shared.handle(event);
                            }
                        }
                        shared.serve();
                    }
                })
                .map_err(|e| Error::msg(format!("dispatcher: cannot start its thread: {e}")))?
        };
        Ok(Self {
            shared,
            options,
            _declarations: Declarations {
                _queryables: vec![work, redo, status],
                _written: written,
                _collector: collector,
            },
            ticker: Some(ticker),
            ticker_stop,
        })
    }

    /// Tickets issued, frames handed out, and frames queued again after a loss.
    pub fn counts(&self) -> (u64, u64, u64) {
        let s = self.shared.lock();
        (s.next_ticket, s.handed_out, s.requeued)
    }
}

impl Sink for WorkQueue {
    fn write(&mut self, frame: &Frame) -> Result<()> {
        // Only this thread issues tickets; encode without holding the lock.
        let ticket = self.shared.lock().next_ticket;
        let payload = ZBytes::from(codec::encode(frame, ticket, self.options.encode));
        let mut s = self.shared.lock();
        let mut last_note = Instant::now();
        while s.retained.len() >= self.options.window {
            if s.collector_lost() {
                return Err(Error::msg(format!(
                    "dispatcher: no collector for {COLLECTOR_GRACE:?} and the window of {} frames is full; \
                     frames from ticket {} on were not delivered",
                    self.options.window, s.written
                )));
            }
            s = self.shared.wait_changed(s, Duration::from_secs(1));
            if last_note.elapsed() >= Duration::from_secs(10) {
                tracing::info!(
                    "dispatcher: window of {} frames full, waiting for the collector (written up to ticket {})",
                    self.options.window,
                    s.written
                );
                last_note = Instant::now();
            }
        }
        s.retained.insert(ticket, payload);
        s.pending.push_back(ticket);
        s.next_ticket += 1;
        drop(s);
        self.shared.serve();
        Ok(())
    }

    fn finish(&mut self) -> Result<()> {
        self.shared.lock().finished = true;
        self.shared.serve();
        let deadline = Instant::now() + self.options.drain_timeout;
        let mut s = self.shared.lock();
        let mut last_note = Instant::now();
        while !s.all_written() && Instant::now() < deadline && !s.collector_lost() {
            s = self.shared.wait_changed(s, Duration::from_millis(200));
            if last_note.elapsed() >= Duration::from_secs(10) {
                tracing::info!(
                    "dispatcher: source done; the collector has written {} of {} frames",
                    s.written,
                    s.next_ticket
                );
                last_note = Instant::now();
            }
        }
        let (written, total) = (s.written, s.next_ticket);
        drop(s);
        // Tell the workers that are waiting; the others find no queue and end too.
        self.shared.serve();
        std::thread::sleep(TICK);
        self.ticker_stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.ticker.take() {
            let _ = t.join();
        }
        if written < total {
            return Err(Error::msg(format!(
                "dispatcher: the collector confirmed {written} of {total} frames (drain timeout {:?}, \
                 no collector for {COLLECTOR_GRACE:?} ends the wait); frames from ticket {written} on may be \
                 missing from its output",
                self.options.drain_timeout
            )));
        }
        let (_, handed_out, requeued) = self.counts();
        tracing::info!("dispatcher: {total} frames, {handed_out} hand-outs, {requeued} queued again after a loss");
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::zenoh_session::open_session;
    use crate::PointCloud;

    #[test]
    fn replies_are_sent_from_our_thread_never_from_a_zenoh_callback() {
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let endpoint = vec![format!("tcp/127.0.0.1:{port}")];
        let keys = Keys::new(&format!("lidarflow-test/{}/dispatch", std::process::id()));
        let here = open_session("peer", &[], &endpoint, false).unwrap();
        let options = WorkQueueOptions {
            window: 4,
            drain_timeout: Duration::from_secs(1),
            encode: EncodeOptions::default(),
        };
        let mut queue = WorkQueue::open(here, keys.clone(), options).unwrap();
        let peer = open_session("peer", &endpoint, &[], false).unwrap();
        let _collector = peer.liveliness().declare_token(keys.collector()).wait().unwrap();
        let mut cloud = PointCloud::default();
        cloud.push(1.0, 2.0, 3.0, 0.5);
        queue.write(&Frame::new(0, 7, "lidar", cloud)).unwrap();

        // The first answer may come before the peers meet, or say `idle` before the
        // collector's token is seen: ask until a real one arrives.
        let ask = |selector: String| {
            for _ in 0..50 {
                let replies = peer.get(&selector).timeout(Duration::from_secs(2)).wait().unwrap();
                if let Ok(Ok(sample)) = replies.recv().map(|r| r.into_result()) {
                    let bytes = sample.payload().to_bytes().into_owned();
                    if bytes != b"idle" {
                        return bytes;
                    }
                }
                std::thread::sleep(Duration::from_millis(50));
            }
            panic!("no answer on {selector}");
        };
        let frame = ask(format!("{}?worker=w1", keys.work()));
        let decoded = codec::decode(&frame).expect("the frame handed out");
        assert_eq!((decoded.edge_ticket, decoded.points.x.clone()), (Some(0), vec![1.0]));
        let status: Status = serde_json::from_slice(&ask(keys.status())).unwrap();
        assert_eq!((status.tickets, status.written), (1, 0));
        assert_eq!(
            queue.shared.sent_from_callbacks.load(Ordering::Relaxed),
            0,
            "a reply was sent from inside a Zenoh callback"
        );
    }
}
