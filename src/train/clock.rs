//! The run's clock: training seconds, with evaluation and checkpoints paused out, continuing from
//! a resumed run's seconds.

use std::time::Instant;

pub struct RunClock {
    /// Training seconds before this process started (a resumed run's).
    base: f64,
    start: Instant,
    paused: f64,
}

impl RunClock {
    /// A clock that reads `base` seconds now.
    pub fn starting_at(base: f64) -> Self {
        Self { base, start: Instant::now(), paused: 0.0 }
    }

    /// Training seconds so far: `base + wall time - paused time`.
    pub fn seconds(&self) -> f64 {
        self.base + self.start.elapsed().as_secs_f64() - self.paused
    }

    /// The seconds this process started at.
    pub fn base(&self) -> f64 {
        self.base
    }

    /// Run `f` with the clock stopped; returns its result and the seconds it took.
    pub fn paused<R>(&mut self, f: impl FnOnce() -> R) -> (R, f64) {
        let t0 = Instant::now();
        let r = f();
        let dt = t0.elapsed().as_secs_f64();
        self.paused += dt;
        (r, dt)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paused_time_is_not_training_time() {
        let mut c = RunClock::starting_at(10.0);
        let ((), dt) = c.paused(|| std::thread::sleep(std::time::Duration::from_millis(30)));
        assert!(dt >= 0.03);
        let s = c.seconds();
        // the 30 ms slept are out; what is left is the few microseconds around the call
        assert!((10.0..10.02).contains(&s), "{s}");
    }
}
