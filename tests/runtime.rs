//! Runtime behaviour: ordering through replicas, edge policies, errors, stops, fan-out.

use std::sync::{Arc, Mutex};
use std::time::Duration;

use lidarflow::ops::{BenchSource, Identity};
use lidarflow::runtime::{OnError, Policy};
use lidarflow::{Error, Frame, Operator, Pipeline, Result, RunOptions, Sink, StopHandle};

/// What a recording sink saw.
#[derive(Default)]
struct Seen {
    seqs: Vec<u64>,
    /// (frame address, x-buffer address) per frame.
    addresses: Vec<(usize, usize)>,
    finished: bool,
}

/// Records sequence numbers; optionally slow; optionally stops the run after N frames.
struct Recorder {
    seen: Arc<Mutex<Seen>>,
    delay: Duration,
    stop_after: Option<(usize, StopHandle)>,
}

impl Recorder {
    fn new(seen: &Arc<Mutex<Seen>>) -> Self {
        Self {
            seen: seen.clone(),
            delay: Duration::ZERO,
            stop_after: None,
        }
    }
}

impl Sink for Recorder {
    fn write(&mut self, frame: &Frame) -> Result<()> {
        std::thread::sleep(self.delay);
        let mut seen = self.seen.lock().unwrap();
        seen.seqs.push(frame.seq);
        seen.addresses
            .push((frame as *const Frame as usize, frame.points.x.as_ptr() as usize));
        if let Some((n, stop)) = &self.stop_after {
            if seen.seqs.len() == *n {
                stop.stop();
            }
        }
        Ok(())
    }
    fn finish(&mut self) -> Result<()> {
        self.seen.lock().unwrap().finished = true;
        Ok(())
    }
}

/// Sleeps a pseudo-random 0-3 ms per frame (a function of the sequence number).
struct Jitter;
impl Operator for Jitter {
    fn process(&mut self, frame: Frame) -> Result<Frame> {
        let h = frame.seq.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> 60;
        std::thread::sleep(Duration::from_micros(h * 200));
        Ok(frame)
    }
}

/// Fails on the listed sequence numbers.
struct FailOn(Vec<u64>);
impl Operator for FailOn {
    fn process(&mut self, frame: Frame) -> Result<Frame> {
        if self.0.contains(&frame.seq) {
            return Err(Error::msg("synthetic failure"));
        }
        Ok(frame)
    }
}

fn seen() -> Arc<Mutex<Seen>> {
    Arc::new(Mutex::new(Seen::default()))
}

#[test]
fn replicated_stage_with_random_delays_keeps_order() {
    let out = seen();
    let mut p = Pipeline::new("order");
    p.source("source", BenchSource::new(120, 64));
    p.operator("jitter", "source", || Ok(Jitter)).replicas(4).queue(8);
    p.operator("after", "jitter", || Ok(Identity));
    p.sink("sink", "after", Recorder::new(&out));
    let report = p.run(&RunOptions::default()).unwrap().into_result().unwrap();
    let seen = out.lock().unwrap();
    assert_eq!(seen.seqs, (0..120).collect::<Vec<_>>());
    assert!(seen.finished);
    assert_eq!(report.node("jitter").unwrap().frames_out, 120);
    assert_eq!(report.node("sink").unwrap().frames_in, 120);
}

#[test]
fn block_policy_delivers_every_frame_to_a_slow_sink() {
    let out = seen();
    let mut p = Pipeline::new("block");
    p.source("source", BenchSource::new(60, 16));
    let mut slow = Recorder::new(&out);
    slow.delay = Duration::from_millis(2);
    p.sink("sink", "source", slow).queue(2).policy(Policy::Block);
    let report = p.run(&RunOptions::default()).unwrap().into_result().unwrap();
    assert_eq!(out.lock().unwrap().seqs, (0..60).collect::<Vec<_>>());
    let sink = report.node("sink").unwrap();
    assert_eq!(sink.dropped, 0);
    assert!(sink.queue_max <= 2, "queue_max {} exceeds capacity", sink.queue_max);
}

#[test]
fn drop_oldest_counts_drops_and_keeps_the_rest_in_order() {
    let out = seen();
    let mut p = Pipeline::new("drop");
    p.source("source", BenchSource::new(300, 16));
    let mut slow = Recorder::new(&out);
    slow.delay = Duration::from_millis(1);
    p.sink("sink", "source", slow).queue(2).policy(Policy::DropOldest);
    let report = p.run(&RunOptions::default()).unwrap().into_result().unwrap();
    let seqs = out.lock().unwrap().seqs.clone();
    let sink = report.node("sink").unwrap();
    assert!(sink.dropped > 0, "a 1 ms sink behind a free-running source must drop");
    assert_eq!(
        seqs.len() as u64 + sink.dropped,
        300,
        "every frame is either delivered or counted as dropped"
    );
    assert!(seqs.windows(2).all(|w| w[0] < w[1]), "delivered frames stay in order");
    assert_eq!(*seqs.last().unwrap(), 299, "the newest frame is never the one dropped");
}

#[test]
fn operator_error_names_node_and_sequence_and_sinks_finish() {
    let out = seen();
    let mut p = Pipeline::new("error");
    p.source("source", BenchSource::new(50, 16));
    p.operator("boom", "source", || Ok(FailOn(vec![7])));
    p.sink("sink", "boom", Recorder::new(&out));
    let report = p.run(&RunOptions::default()).unwrap();
    let message = report.error.as_ref().expect("the run must fail").to_string();
    assert!(
        message.contains("node 'boom'") && message.contains("frame 7"),
        "{message}"
    );
    let seen = out.lock().unwrap();
    assert!(seen.finished, "the sink must finish after an error");
    assert!(!seen.seqs.contains(&7), "the failed frame is not passed on");
    assert_eq!(&seen.seqs[..7], &[0, 1, 2, 3, 4, 5, 6]);
    assert!(!report.interrupted);
}

#[test]
fn on_error_skip_reports_failed_frames_and_continues() {
    let out = seen();
    let mut p = Pipeline::new("skip");
    p.source("source", BenchSource::new(30, 16));
    p.operator("flaky", "source", || Ok(FailOn(vec![3, 4, 20])))
        .on_error(OnError::Skip)
        .replicas(2);
    p.sink("sink", "flaky", Recorder::new(&out));
    let report = p.run(&RunOptions::default()).unwrap().into_result().unwrap();
    let expected: Vec<u64> = (0..30).filter(|s| ![3, 4, 20].contains(s)).collect();
    assert_eq!(out.lock().unwrap().seqs, expected);
    assert_eq!(report.node("flaky").unwrap().failed, 3);
}

#[test]
fn panicking_operator_is_reported_as_an_error_of_its_node() {
    struct Panics;
    impl Operator for Panics {
        fn process(&mut self, frame: Frame) -> Result<Frame> {
            if frame.seq == 2 {
                panic!("index out of bounds in test");
            }
            Ok(frame)
        }
    }
    let out = seen();
    let mut p = Pipeline::new("panic");
    p.source("source", BenchSource::new(10, 4));
    p.operator("fragile", "source", || Ok(Panics));
    p.sink("sink", "fragile", Recorder::new(&out));
    let report = p.run(&RunOptions::default()).unwrap();
    let message = report.error.unwrap().to_string();
    assert!(
        message.contains("node 'fragile' failed on frame 2") && message.contains("panicked"),
        "{message}"
    );
    assert!(out.lock().unwrap().finished);
}

#[test]
fn stop_request_mid_run_drains_in_flight_frames_and_finishes_sinks() {
    let out = seen();
    let stop = StopHandle::new();
    let mut p = Pipeline::new("stop");
    p.source("source", BenchSource::new(0, 256)); // endless
    p.operator("stage", "source", || Ok(Jitter)).replicas(2);
    let mut sink = Recorder::new(&out);
    sink.stop_after = Some((40, stop.clone()));
    p.sink("sink", "stage", sink);
    let report = p
        .run(&RunOptions {
            stop,
            ..RunOptions::default()
        })
        .unwrap()
        .into_result()
        .unwrap();
    assert!(report.interrupted);
    let seen = out.lock().unwrap();
    assert!(seen.finished);
    let produced = report.node("source").unwrap().frames_out;
    assert!(produced >= 40);
    assert_eq!(
        seen.seqs,
        (0..produced).collect::<Vec<_>>(),
        "every frame produced before the stop is delivered"
    );
}

#[test]
fn fan_out_shares_one_frame_between_sinks_without_copying_points() {
    let a = seen();
    let b = seen();
    let mut p = Pipeline::new("fanout");
    p.source("source", BenchSource::new(20, 1000));
    p.operator("stage", "source", || Ok(Identity));
    p.sink("mcap", "stage", Recorder::new(&a));
    p.sink("rerun", "stage", Recorder::new(&b));
    p.run(&RunOptions::default()).unwrap().into_result().unwrap();
    let (a, b) = (a.lock().unwrap(), b.lock().unwrap());
    assert_eq!(a.seqs, (0..20).collect::<Vec<_>>());
    assert_eq!(a.seqs, b.seqs);
    // Same Frame allocation and the same point buffer: pointer identity.
    assert_eq!(a.addresses, b.addresses);
}

#[test]
fn stage_keeps_the_point_buffer_it_was_given() {
    // A linear chain moves the frame: the buffer the source allocated reaches the sink.
    struct Mark(Arc<Mutex<Vec<usize>>>);
    impl Operator for Mark {
        fn process(&mut self, frame: Frame) -> Result<Frame> {
            self.0.lock().unwrap().push(frame.points.x.as_ptr() as usize);
            Ok(frame)
        }
    }
    let marks = Arc::new(Mutex::new(Vec::new()));
    let out = seen();
    let mut p = Pipeline::new("move");
    p.source("source", BenchSource::new(10, 1000));
    let m = marks.clone();
    p.operator("mark", "source", move || Ok(Mark(m.clone())));
    p.operator("stage", "mark", || Ok(Identity));
    p.sink("sink", "stage", Recorder::new(&out));
    p.run(&RunOptions::default()).unwrap().into_result().unwrap();
    let at_sink: Vec<usize> = out.lock().unwrap().addresses.iter().map(|a| a.1).collect();
    assert_eq!(*marks.lock().unwrap(), at_sink);
}

#[test]
fn malformed_graph_from_code_is_rejected_before_running() {
    let mut p = Pipeline::new("bad");
    p.source("source", BenchSource::new(1, 1));
    p.sink("sink", "nowhere", lidarflow::ops::NullSink::default());
    let message = p.run(&RunOptions::default()).err().unwrap().to_string();
    assert!(
        message.contains("sink.inputs") && message.contains("'nowhere'"),
        "{message}"
    );
}
