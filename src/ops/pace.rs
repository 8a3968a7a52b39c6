//! Replay at a chosen speed: sources that read recorded or simulated time wait
//! until a frame is due, waking often enough to notice a stop.

use std::time::{Duration, Instant};

use crate::runtime::StopHandle;

/// Holds frames back to `rate` × recorded speed; rate 0 never waits.
#[derive(Debug, Clone)]
pub struct Pace {
    rate: f64,
    start: Option<(Instant, f64)>,
}

impl Pace {
    /// Pacing at `rate` (1.0 = as recorded, 0 = as fast as possible).
    pub fn new(rate: f64) -> Self {
        Self { rate, start: None }
    }

    /// Wait until stream time `t` seconds is due; the first call sets the origin.
    pub fn wait(&mut self, t: f64, stop: &StopHandle) {
        if self.rate <= 0.0 {
            return;
        }
        let (wall0, t0) = *self.start.get_or_insert((Instant::now(), t));
        let due = wall0 + Duration::from_secs_f64((t - t0).max(0.0) / self.rate);
        while !stop.is_stopped() {
            let now = Instant::now();
            if now >= due {
                break;
            }
            std::thread::sleep((due - now).min(Duration::from_millis(20)));
        }
    }

    /// Forget the origin (a looping source starts its next pass).
    pub fn restart(&mut self) {
        self.start = None;
    }
}
