//! The collector: the source end of a results edge (the `collector`
//! operator). It restores the dispatcher's order, drops duplicates,
//! and has frames processed again when the worker holding them dies or when
//! one is overdue.

use std::collections::{BTreeMap, HashMap, HashSet, VecDeque};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use crossbeam_channel::Receiver;
use zenoh::bytes::ZBytes;
use zenoh::sample::SampleKind;
use zenoh::Wait;

use super::codec;
use super::{payload_text, worker_id_of, Keys, Status};
use crate::error::{Error, Result};
use crate::frame::Frame;
use crate::runtime::{Source, StopHandle, WriteReceipts};

/// How often the dispatcher's status is asked for while results are awaited.
const STATUS_EVERY: Duration = Duration::from_millis(250);

/// Who holds what, as the collector has heard it.
#[derive(Default)]
struct Ledger {
    /// Ticket → worker it was last handed to, until its result arrives.
    outstanding: HashMap<u64, (String, Instant)>,
    /// Workers whose token disappeared.
    dead: HashSet<String>,
    /// Tickets to ask the dispatcher for again.
    redo: Vec<u64>,
}

impl Ledger {
    fn assigned(&mut self, ticket: u64, worker: String) {
        if self.dead.contains(&worker) {
            // The notice came after the worker's death: its frame is lost already.
            self.redo.push(ticket);
        }
        self.outstanding.insert(ticket, (worker, Instant::now()));
    }

    /// Mark `worker` dead; returns the tickets it held, queued for a redo.
    fn worker_died(&mut self, worker: &str) -> Vec<u64> {
        self.dead.insert(worker.to_string());
        let mut lost: Vec<u64> = self
            .outstanding
            .iter()
            .filter(|(_, (w, _))| w == worker)
            .map(|(t, _)| *t)
            .collect();
        lost.sort_unstable();
        self.redo.extend(&lost);
        lost
    }
}

/// The watermark, advanced once the collector's sinks have written a frame
/// (and synced it to their files), never when it is merely handed on: a
/// collector killed with frames still queued leaves them to the next one.
struct Watermark {
    /// (sequence number, watermark once it is written) of frames handed on, oldest first.
    emitted: Mutex<VecDeque<(u64, u64)>>,
    publisher: zenoh::pubsub::Publisher<'static>,
    /// The collector's presence and its session outlive the source: they last
    /// until the sinks have written the last frame and it is confirmed.
    _token: zenoh::liveliness::LivelinessToken,
    _session: zenoh::Session,
}

impl WriteReceipts for Watermark {
    fn written_below(&self, seq: u64) {
        let mut emitted = self.emitted.lock().unwrap_or_else(|p| p.into_inner());
        let mut watermark = None;
        while emitted.front().is_some_and(|(s, _)| *s < seq) {
            watermark = emitted.pop_front().map(|(_, w)| w);
        }
        drop(emitted);
        if let Some(w) = watermark {
            if let Err(e) = self.publisher.put(w.to_string()).wait() {
                tracing::warn!("collector: cannot publish the watermark: {e}");
            }
        }
    }
}

/// Options of [`Collector`].
#[derive(Debug, Clone, Copy)]
pub struct CollectorOptions {
    /// A ticket awaited this long after it was handed out (or after the last
    /// progress) is asked for again.
    pub redo_after: Duration,
    /// Requests for one ticket before the collector gives up on it.
    pub max_attempts: u32,
}

/// Results from the workers, in the dispatcher's order, each once.
pub struct Collector {
    session: zenoh::Session,
    keys: Keys,
    options: CollectorOptions,
    ledger: Arc<Mutex<Ledger>>,
    /// Results as they came (held, not copied: decoded from their own buffers).
    results: Receiver<ZBytes>,
    _declarations: (
        zenoh::pubsub::Subscriber<()>,
        zenoh::pubsub::Subscriber<()>,
        zenoh::pubsub::Subscriber<()>,
    ),
    watermark: Arc<Watermark>,
    ready: BTreeMap<u64, Frame>,
    next: u64,
    total: Option<u64>,
    issued: u64,
    last_progress: Instant,
    last_status: Option<Instant>,
    attempts: HashMap<u64, u32>,
    emitted: u64,
    duplicates: u64,
    undecodable: u64,
    redone: u64,
}

fn declare_err(key: &str, e: impl std::fmt::Display) -> Error {
    Error::msg(format!("collector: cannot declare on '{key}': {e}"))
}

fn lock(ledger: &Mutex<Ledger>) -> MutexGuard<'_, Ledger> {
    ledger.lock().unwrap_or_else(|poisoned| poisoned.into_inner())
}

impl Collector {
    /// Collect the job under `keys`. Subscriptions are declared before the
    /// collector's token, so no worker is given work before results can arrive.
    pub fn open(session: zenoh::Session, keys: Keys, options: CollectorOptions) -> Result<Self> {
        // Unbounded: the dispatcher's window bounds what can be in flight.
        let (tx, results) = crossbeam_channel::unbounded();
        let results_sub = session
            .declare_subscriber(keys.results())
            .callback(move |sample| {
                let _ = tx.send(sample.payload().clone());
            })
            .wait()
            .map_err(|e| declare_err(&keys.results(), e))?;
        let ledger = Arc::new(Mutex::new(Ledger::default()));
        let on_assigned = ledger.clone();
        let assigned_sub = session
            .declare_subscriber(keys.assigned())
            .callback(move |sample| {
                let text = payload_text(sample.payload());
                let mut parts = text.split_whitespace();
                if let (Some(Ok(ticket)), Some(worker)) = (parts.next().map(str::parse), parts.next()) {
                    lock(&on_assigned).assigned(ticket, worker.to_string());
                }
            })
            .wait()
            .map_err(|e| declare_err(&keys.assigned(), e))?;
        let on_liveliness = ledger.clone();
        let workers_sub = session
            .liveliness()
            .declare_subscriber(keys.workers())
            .history(true)
            .callback(move |sample| {
                let worker = worker_id_of(sample.key_expr().as_str()).to_string();
                if sample.kind() == SampleKind::Delete {
                    let lost = lock(&on_liveliness).worker_died(&worker);
                    if lost.is_empty() {
                        tracing::info!("collector: worker {worker} left");
                    } else {
                        tracing::warn!(
                            "collector: worker {worker} is gone holding tickets {lost:?}; they will be processed again"
                        );
                    }
                } else {
                    tracing::info!("collector: worker {worker} joined");
                }
            })
            .wait()
            .map_err(|e| declare_err(&keys.workers(), e))?;
        let written = session
            .declare_publisher(keys.written())
            .wait()
            .map_err(|e| declare_err(&keys.written(), e))?;
        let token = session
            .liveliness()
            .declare_token(keys.collector())
            .wait()
            .map_err(|e| declare_err(&keys.collector(), e))?;
        let watermark = Arc::new(Watermark {
            emitted: Mutex::new(VecDeque::new()),
            publisher: written,
            _token: token,
            _session: session.clone(),
        });
        Ok(Self {
            session,
            keys,
            options,
            ledger,
            results,
            _declarations: (results_sub, assigned_sub, workers_sub),
            watermark,
            ready: BTreeMap::new(),
            next: 0,
            total: None,
            issued: 0,
            last_progress: Instant::now(),
            last_status: None,
            attempts: HashMap::new(),
            emitted: 0,
            duplicates: 0,
            undecodable: 0,
            redone: 0,
        })
    }

    /// Take one result; one that does not decode is dropped and counted, and
    /// its frame comes again through the redo path (the ticket stays awaited).
    fn take_result(&mut self, bytes: &[u8]) {
        let frame = match codec::decode(bytes) {
            Ok(frame) => frame,
            Err(e) => {
                self.undecodable += 1;
                tracing::warn!(
                    "collector: dropped a result on '{}' that does not decode: {e}",
                    self.keys.results()
                );
                return;
            }
        };
        let ticket = frame.edge_ticket.unwrap_or(frame.seq);
        lock(&self.ledger).outstanding.remove(&ticket);
        if ticket < self.next || self.ready.contains_key(&ticket) {
            self.duplicates += 1;
        } else {
            self.ready.insert(ticket, frame);
        }
    }

    /// Ask the dispatcher for lost and overdue tickets again.
    fn request_redos(&mut self) -> Result<()> {
        let mut tickets = std::mem::take(&mut lock(&self.ledger).redo);
        // The head ticket is overdue when nothing came out for `redo_after` and it
        // exists: handed out (a notice was heard) or issued (the status says so).
        let exists = self.issued > self.next || lock(&self.ledger).outstanding.contains_key(&self.next);
        let overdue = self.last_progress.elapsed() >= self.options.redo_after && !self.ready.contains_key(&self.next);
        if overdue && exists {
            tracing::warn!(
                "collector: no result for ticket {} in {:?}; asking for it again",
                self.next,
                self.options.redo_after
            );
            tickets.push(self.next);
            self.last_progress = Instant::now();
        }
        tickets.retain(|t| *t >= self.next && !self.ready.contains_key(t));
        tickets.sort_unstable();
        tickets.dedup();
        if tickets.is_empty() {
            return Ok(());
        }
        for t in &tickets {
            let n = self.attempts.entry(*t).or_default();
            *n += 1;
            if *n > self.options.max_attempts {
                return Err(Error::msg(format!(
                    "collector: ticket {t} was asked for {} times and never arrived; giving up",
                    self.options.max_attempts
                )));
            }
        }
        let list = tickets.iter().map(u64::to_string).collect::<Vec<_>>().join(" ");
        let replies = self
            .session
            .get(self.keys.redo())
            .payload(list.clone())
            .timeout(Duration::from_secs(5))
            .wait()
            .map_err(|e| Error::msg(format!("collector: query '{}': {e}", self.keys.redo())))?;
        let answered = replies.recv().is_ok();
        if answered {
            self.redone += tickets.len() as u64;
            tracing::info!("collector: asked again for tickets {list}");
        } else {
            // No dispatcher to answer: try again on the next round.
            lock(&self.ledger).redo.extend(tickets);
        }
        Ok(())
    }

    fn poll_status(&mut self) {
        if self.last_status.is_some_and(|t| t.elapsed() < STATUS_EVERY) {
            return;
        }
        self.last_status = Some(Instant::now());
        let Ok(replies) = self
            .session
            .get(self.keys.status())
            .timeout(Duration::from_secs(2))
            .wait()
        else {
            return;
        };
        while let Ok(reply) = replies.recv() {
            let Ok(sample) = reply.result() else { continue };
            let text = payload_text(sample.payload());
            if let Ok(status) = serde_json::from_str::<Status>(&text) {
                self.issued = status.tickets;
                if self.next < status.written {
                    // A collector before this one wrote those; the dispatcher holds them no more.
                    tracing::warn!(
                        "collector: tickets below {} were written by an earlier collector; starting there",
                        status.written
                    );
                    self.next = status.written;
                    self.ready = self.ready.split_off(&self.next);
                    // Results published while no collector listened are gone: ask for every
                    // ticket handed out since (duplicates of those still in flight are dropped).
                    let missing = (self.next..status.tickets).filter(|t| !self.ready.contains_key(t));
                    lock(&self.ledger).redo.extend(missing);
                }
                if status.finished {
                    self.total = Some(status.tickets);
                }
            }
        }
    }
}

impl Source for Collector {
    fn next(&mut self, stop: &StopHandle) -> Result<Option<Frame>> {
        loop {
            if let Some(frame) = self.ready.remove(&self.next) {
                self.next += 1;
                self.emitted += 1;
                self.last_progress = Instant::now();
                let mut emitted = self.watermark.emitted.lock().unwrap_or_else(|p| p.into_inner());
                emitted.push_back((frame.seq, self.next));
                drop(emitted);
                return Ok(Some(Frame {
                    edge_ticket: None,
                    ..frame
                }));
            }
            if self.total.is_some_and(|t| self.next >= t) || stop.is_stopped() {
                return Ok(None);
            }
            self.request_redos()?;
            match self.results.recv_timeout(Duration::from_millis(50)) {
                Ok(bytes) => self.take_result(&bytes.to_bytes()),
                Err(_) => self.poll_status(),
            }
            while let Ok(bytes) = self.results.try_recv() {
                self.take_result(&bytes.to_bytes());
            }
        }
    }

    fn write_receipts(&self) -> Option<Arc<dyn WriteReceipts>> {
        Some(self.watermark.clone())
    }

    fn finish(&mut self) -> Result<()> {
        tracing::info!(
            "collector: {} frames in order (up to ticket {}), {} duplicates dropped, {} undecodable results dropped, {} asked for again",
            self.emitted,
            self.next,
            self.duplicates,
            self.undecodable,
            self.redone
        );
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_dead_workers_outstanding_tickets_are_queued_again() {
        let mut ledger = Ledger::default();
        ledger.assigned(0, "a".into());
        ledger.assigned(1, "b".into());
        ledger.assigned(2, "a".into());
        ledger.outstanding.remove(&0); // ticket 0's result arrived
        assert_eq!(ledger.worker_died("a"), vec![2]);
        assert_eq!(ledger.worker_died("c"), Vec::<u64>::new());
        assert_eq!(ledger.redo, vec![2]);
    }

    #[test]
    fn a_notice_heard_after_the_workers_death_is_queued_again_at_once() {
        let mut ledger = Ledger::default();
        assert!(ledger.worker_died("a").is_empty());
        ledger.assigned(5, "a".into());
        ledger.assigned(6, "b".into());
        assert_eq!(ledger.redo, vec![5]);
    }
}
