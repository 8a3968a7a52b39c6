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

/// What one of the dispatcher's queryables does with a query.
type QueryHandler = Box<dyn Fn(&Shared, Query) + Send + Sync>;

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
        });
        let queryable = |key: String, on_query: QueryHandler| {
            let shared = shared.clone();
            session
                .declare_queryable(&key)
                .callback(move |query| on_query(&shared, query))
                .wait()
                .map_err(|e| declare_err(&key, e))
        };
        let work = queryable(
            keys.work(),
            Box::new(|shared, query| {
                shared.lock().waiting.push_back((query, Instant::now()));
                shared.serve();
            }),
        )?;
        let redo = queryable(
            keys.redo(),
            Box::new(|shared, query| {
                let text = query.payload().map(payload_text).unwrap_or_default();
                let tickets = parse_tickets(&text);
                let queued = shared.requeue(&tickets);
                tracing::info!("dispatcher: collector asked again for tickets {tickets:?}; {queued} queued");
                let _ = query.reply(shared.keys.redo(), queued.to_string()).wait();
                shared.serve();
            }),
        )?;
        let status = queryable(
            keys.status(),
            Box::new(|shared, query| {
                let json = serde_json::to_string(&shared.status()).expect("status serialises");
                let _ = query
                    .reply(shared.keys.status(), json)
                    .encoding(Encoding::APPLICATION_JSON)
                    .wait();
            }),
        )?;
        let on_written = shared.clone();
        let written = session
            .declare_subscriber(keys.written())
            .callback(move |sample| {
                let text = payload_text(sample.payload());
                if let Ok(watermark) = text.trim().parse() {
                    on_written.mark_written(watermark);
                    on_written.serve();
                }
            })
            .wait()
            .map_err(|e| declare_err(&keys.written(), e))?;
        let on_collector = shared.clone();
        let collector = session
            .liveliness()
            .declare_subscriber(keys.collector())
            .history(true)
            .callback(move |sample| {
                let present = sample.kind() == SampleKind::Put;
                let mut s = on_collector.lock();
                s.collector_absent_since = (!present).then(Instant::now);
                if present {
                    tracing::info!("dispatcher: collector present");
                } else if !s.all_written() {
                    tracing::warn!("dispatcher: collector gone; holding work until one is back");
                }
                drop(s);
                on_collector.serve();
            })
            .wait()
            .map_err(|e| declare_err(&keys.collector(), e))?;

        let ticker_stop = Arc::new(AtomicBool::new(false));
        let ticker = {
            let shared = shared.clone();
            let stop = ticker_stop.clone();
            std::thread::Builder::new()
                .name("dispatcher-tick".into())
                .spawn(move || {
                    while !stop.load(Ordering::Relaxed) {
                        std::thread::sleep(TICK);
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
