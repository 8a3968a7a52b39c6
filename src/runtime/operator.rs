//! The three kinds of node a pipeline is made of.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use crate::error::Result;
use crate::frame::Frame;

/// Produces frames: a file reader, a live subscriber, a simulator.
pub trait Source: Send {
    /// The next frame, or `None` at the end of the stream. A live source that
    /// blocks waiting for data should return `None` soon after `stop` is set.
    fn next(&mut self, stop: &StopHandle) -> Result<Option<Frame>>;

    /// How many frames the source will produce, when it knows (progress bar).
    fn len_hint(&self) -> Option<u64> {
        None
    }

    /// Called once after the last frame.
    fn finish(&mut self) -> Result<()> {
        Ok(())
    }

    /// Input the source lost before it became frames, reported in the node's
    /// metrics (`failed`, `dropped`) at the end of the run.
    fn losses(&self) -> SourceLosses {
        SourceLosses::default()
    }

    /// Where to report how far the pipeline's sinks have written, for a source
    /// that must not forget a frame before it is in every output (the
    /// distributed collector). When some source returns one, every sink
    /// [`Sink::sync`]s after each frame, and then the receipts hear the
    /// sequence number below which every frame is written.
    fn write_receipts(&self) -> Option<Arc<dyn WriteReceipts>> {
        None
    }
}

/// Told how far a pipeline's sinks have written (see [`Source::write_receipts`]).
pub trait WriteReceipts: Send + Sync {
    /// Every frame with a sequence number below `seq` that reached the sinks is
    /// written by all of them and synced to their outputs. Called from sink
    /// threads, with `seq` rising.
    fn written_below(&self, seq: u64);
}

/// What a source lost of its input: a live source cannot stop for a bad
/// sample, nor wait for a slow pipeline.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SourceLosses {
    /// Messages skipped because they could not be decoded.
    pub malformed: u64,
    /// Messages dropped because the pipeline was behind (drop-oldest).
    pub dropped: u64,
}

/// Transforms one frame at a time: a processing stage.
pub trait Operator: Send {
    /// Process one frame. The frame is owned: annotate it in place and return it.
    fn process(&mut self, frame: Frame) -> Result<Frame>;

    /// Called once after the last frame.
    fn finish(&mut self) -> Result<()> {
        Ok(())
    }
}

/// Consumes frames: writes files, publishes, visualises.
pub trait Sink: Send {
    /// Consume one frame. Frames arrive in sequence order.
    fn write(&mut self, frame: &Frame) -> Result<()>;

    /// Take a frame by shared ownership. The runtime calls this; the default
    /// borrows it for [`Sink::write`]. Override to keep or recycle frames.
    fn consume(&mut self, frame: Arc<Frame>) -> Result<()> {
        self.write(&frame)
    }

    /// Make what was written so far survive the process being killed (an MCAP
    /// file ends its chunk and flushes it to the file). Called after each frame
    /// only when a source asks for write receipts; the default does nothing.
    fn sync(&mut self) -> Result<()> {
        Ok(())
    }

    /// Called exactly once at the end, after errors and Ctrl-C too: finish the output.
    fn finish(&mut self) -> Result<()>;

    /// Files this sink wrote, reported to the user at the end of a run.
    fn outputs(&self) -> Vec<PathBuf> {
        Vec::new()
    }
}

/// Builds one instance of an operator; a node with `replicas = N` calls it N times.
pub type OperatorFactory = Box<dyn Fn() -> Result<Box<dyn Operator>> + Send + Sync>;

/// A shared flag that asks the pipeline to stop: sources end, in-flight frames
/// drain, sinks finish. Cloning shares the flag.
#[derive(Debug, Clone, Default)]
pub struct StopHandle(Arc<AtomicBool>);

impl StopHandle {
    /// A fresh, unset flag.
    pub fn new() -> Self {
        Self::default()
    }

    /// Ask the pipeline to stop.
    pub fn stop(&self) {
        self.0.store(true, Ordering::SeqCst);
    }

    /// Whether a stop was asked for.
    pub fn is_stopped(&self) -> bool {
        self.0.load(Ordering::SeqCst)
    }

    /// Stop on the first Ctrl-C or SIGTERM; a second one exits at once (code 130).
    /// Can be installed once per process.
    pub fn stop_on_signals(&self) -> Result<()> {
        let flag = self.clone();
        ctrlc::set_handler(move || {
            if flag.is_stopped() {
                eprintln!("lidarflow: second interrupt, exiting without finishing outputs");
                std::process::exit(130);
            }
            eprintln!(
                "lidarflow: stopping: draining in-flight frames and finishing outputs (interrupt again to abort)"
            );
            flag.stop();
        })
        .map_err(|e| crate::Error::msg(format!("cannot install the Ctrl-C handler: {e}")))
    }
}
