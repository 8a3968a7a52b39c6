//! The runtime allocates nothing proportional to the point count per hop.
//!
//! A counting global allocator measures the bytes allocated while frames of
//! 125,000 points that were built beforehand pass through five no-op stages.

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

#[test]
fn per_hop_allocation_is_independent_of_point_count() {
    const FRAMES: usize = 40;
    const POINTS: usize = 125_000;
    let frames: Vec<Frame> = (0..FRAMES)
        .rev()
        .map(|i| Frame::new(i as u64, 0, "alloc", synthetic_cloud(POINTS, i as u64)))
        .collect();
    let mut p = Pipeline::new("alloc");
    p.source("source", Prebuilt(Mutex::new(frames)));
    let mut last = "source".to_string();
    for s in 0..5 {
        let id = format!("stage{s}");
        p.operator(&id, &last, || Ok(Identity));
        last = id;
    }
    p.sink("sink", &last, Keep(Vec::with_capacity(FRAMES)));
    COUNTING.store(true, Ordering::SeqCst);
    let report = p.run(&RunOptions::default()).unwrap();
    COUNTING.store(false, Ordering::SeqCst);
    assert!(report.error.is_none());
    assert_eq!(report.node("sink").unwrap().frames_in, FRAMES as u64);
    let per_frame = BYTES.load(Ordering::SeqCst) / FRAMES as u64;
    let frame_bytes = (POINTS * 16) as u64;
    eprintln!("allocated per frame through 5 hops: {per_frame} bytes (points: {frame_bytes} bytes)");
    // Threads, channels and metrics cost a fixed amount spread over the frames;
    // anything proportional to the points would be at least one frame's 2 MB.
    assert!(
        per_frame < 64 * 1024,
        "{per_frame} bytes allocated per frame (a frame's points are {frame_bytes} bytes)"
    );
}
