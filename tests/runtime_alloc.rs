//! The runtime allocates nothing proportional to the point count per hop, and
//! exactly one copy of the frame for an operator that shares its input.
//!
//! A counting global allocator measures the bytes allocated while frames of
//! 125,000 points that were built beforehand pass through no-op stages.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Mutex;

use lidarflow::ops::{synthetic_cloud, Identity};
use lidarflow::{Frame, Pipeline, Result, RunOptions, Sink, Source, StopHandle};

struct Counting;
static COUNTING: AtomicBool = AtomicBool::new(false);
static BYTES: AtomicU64 = AtomicU64::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            BYTES.fetch_add(layout.size() as u64, Ordering::Relaxed);
        }
        System.alloc(layout)
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        System.dealloc(ptr, layout)
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

struct Prebuilt(Mutex<Vec<Frame>>);
impl Source for Prebuilt {
    fn next(&mut self, _: &StopHandle) -> Result<Option<Frame>> {
        Ok(self.0.get_mut().unwrap().pop())
    }
}

struct Keep(Vec<std::sync::Arc<Frame>>);
impl Sink for Keep {
    fn write(&mut self, _: &Frame) -> Result<()> {
        Ok(())
    }
    fn consume(&mut self, frame: std::sync::Arc<Frame>) -> Result<()> {
        // Dropping 2 MB frames is the sink's business; keep them so frees do not blur the count.
        self.0.push(frame);
        Ok(())
    }
    fn finish(&mut self) -> Result<()> {
        Ok(())
    }
}

/// Frames built before counting starts, newest last (the source pops).
fn prebuilt(frames: usize, points: usize) -> Prebuilt {
    Prebuilt(Mutex::new(
        (0..frames)
            .rev()
            .map(|i| Frame::new(i as u64, 0, "alloc", synthetic_cloud(points, i as u64)))
            .collect(),
    ))
}

/// Bytes allocated while `p` runs, per frame.
fn counted_run(p: Pipeline, frames: usize) -> (u64, lidarflow::RunReport) {
    BYTES.store(0, Ordering::SeqCst);
    COUNTING.store(true, Ordering::SeqCst);
    let report = p.run(&RunOptions::default()).unwrap();
    COUNTING.store(false, Ordering::SeqCst);
    (BYTES.load(Ordering::SeqCst) / frames as u64, report)
}

/// One test at a time: the allocator's count is global.
static SERIAL: Mutex<()> = Mutex::new(());

#[test]
fn an_operator_sharing_its_input_gets_exactly_one_copy() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    const FRAMES: usize = 20;
    const POINTS: usize = 125_000;
    // The source feeds a sink that holds every frame past the run, and an operator:
    // the operator cannot take a frame the sink holds, so it gets a copy. (A frame the
    // other node has already let go of is taken without one.)
    let held = std::sync::Arc::new(Mutex::new(Vec::with_capacity(FRAMES)));
    let mut p = Pipeline::new("fan-out");
    p.source("source", prebuilt(FRAMES, POINTS));
    p.sink("keep", "source", Hold(held.clone()));
    p.operator("stage", "source", || Ok(Identity));
    p.sink("sink", "stage", Keep(Vec::with_capacity(FRAMES)));
    let (per_frame, report) = counted_run(p, FRAMES);
    assert!(report.error.is_none());
    let frame_bytes = (POINTS * 16) as u64;
    eprintln!("allocated per frame with one shared-input operator: {per_frame} bytes (points: {frame_bytes})");
    assert!(
        per_frame >= frame_bytes && per_frame < frame_bytes + 64 * 1024,
        "one copy of the points per frame, no more: {per_frame} bytes for {frame_bytes}"
    );
    assert_eq!(held.lock().unwrap().len(), FRAMES);
}

/// Keeps every frame in a list that outlives the pipeline.
struct Hold(std::sync::Arc<Mutex<Vec<std::sync::Arc<Frame>>>>);
impl Sink for Hold {
    fn write(&mut self, _: &Frame) -> Result<()> {
        Ok(())
    }
    fn consume(&mut self, frame: std::sync::Arc<Frame>) -> Result<()> {
        self.0.lock().unwrap().push(frame);
        Ok(())
    }
    fn finish(&mut self) -> Result<()> {
        Ok(())
    }
}

#[test]
fn per_hop_allocation_is_independent_of_point_count() {
    let _one = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    const FRAMES: usize = 40;
    const POINTS: usize = 125_000;
    let mut p = Pipeline::new("alloc");
    p.source("source", prebuilt(FRAMES, POINTS));
    let mut last = "source".to_string();
    for s in 0..5 {
        let id = format!("stage{s}");
        p.operator(&id, &last, || Ok(Identity));
        last = id;
    }
    p.sink("sink", &last, Keep(Vec::with_capacity(FRAMES)));
    let (per_frame, report) = counted_run(p, FRAMES);
    assert!(report.error.is_none());
    assert_eq!(report.node("sink").unwrap().frames_in, FRAMES as u64);
    let frame_bytes = (POINTS * 16) as u64;
    eprintln!("allocated per frame through 5 hops: {per_frame} bytes (points: {frame_bytes} bytes)");
    // Threads, channels and metrics cost a fixed amount spread over the frames;
    // anything proportional to the points would be at least one frame's 2 MB.
    assert!(
        per_frame < 64 * 1024,
        "{per_frame} bytes allocated per frame (a frame's points are {frame_bytes} bytes)"
    );
}
