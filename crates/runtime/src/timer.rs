//! Absolute-deadline periodic timing with a configurable wait strategy, overrun
//! counting and skip-ahead.

use serde::{Deserialize, Serialize};

use crate::clock::{now_ns, sleep_until_ns};

/// How a loop waits for its next deadline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum WaitKind {
    /// `clock_nanosleep(TIMER_ABSTIME)` to the deadline.
    Sleep,
    /// Busy-wait on the clock (100 % CPU: under SCHED_FIFO the kernel's RT throttling
    /// stalls it for 50 ms every second).
    Spin,
    /// Sleep to `spin_us` before the deadline, then busy-wait the rest.
    Hybrid,
}

/// The wait strategy of a periodic loop.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WaitStrategy {
    /// Sleep, spin or hybrid. Default `hybrid`.
    pub kind: WaitKind,
    /// Busy-wait window before each deadline for `hybrid`, µs: must exceed the
    /// machine's sleep wake-up latency at the percentile you care about (here p99
    /// 17 µs, so 20 µs left ~1 % of wake-ups late and 30 µs none; bench/README.md).
    /// 0 to 1 000 000 (or a string: "30us"). Default 30.
    #[serde(deserialize_with = "crate::units::de_us")]
    pub spin_us: u64,
}

impl Default for WaitStrategy {
    fn default() -> Self {
        WaitStrategy {
            kind: WaitKind::Hybrid,
            spin_us: 30,
        }
    }
}

impl WaitStrategy {
    /// Waits until `deadline_ns` (CLOCK_MONOTONIC) and returns the wake-up time.
    #[inline]
    pub fn wait_until(&self, deadline_ns: u64) -> u64 {
        match self.kind {
            WaitKind::Sleep => sleep_until_ns(deadline_ns),
            WaitKind::Spin => spin_until(deadline_ns),
            WaitKind::Hybrid => {
                let early = deadline_ns.saturating_sub(self.spin_us * 1000);
                if now_ns() < early {
                    sleep_until_ns(early);
                }
                spin_until(deadline_ns);
            }
        }
        now_ns()
    }
}

#[inline]
fn spin_until(deadline_ns: u64) {
    while now_ns() < deadline_ns {
        std::hint::spin_loop();
    }
}

/// One wake-up of a [`PeriodicTimer`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Wake {
    /// The deadline this wake-up was scheduled for, ns.
    pub scheduled_ns: u64,
    /// When the thread actually ran, ns.
    pub actual_ns: u64,
    /// Whole periods skipped because the loop overran (0 normally).
    pub skipped: u64,
}

impl Wake {
    /// Wake-up lateness (actual minus scheduled), ns.
    pub fn jitter_ns(&self) -> u64 {
        self.actual_ns.saturating_sub(self.scheduled_ns)
    }
}

/// A periodic timer on absolute deadlines `start + k·period`.
#[derive(Debug, Clone, Copy)]
pub struct PeriodicTimer {
    period_ns: u64,
    next_ns: u64,
    strategy: WaitStrategy,
    overruns: u64,
}

impl PeriodicTimer {
    /// First deadline at `start_ns`.
    pub fn new(start_ns: u64, period_ns: u64, strategy: WaitStrategy) -> Self {
        PeriodicTimer {
            period_ns: period_ns.max(1),
            next_ns: start_ns,
            strategy,
            overruns: 0,
        }
    }

    /// The next deadline, ns.
    pub fn next_deadline(&self) -> u64 {
        self.next_ns
    }

    /// Periods skipped so far.
    pub fn overruns(&self) -> u64 {
        self.overruns
    }

    /// Waits for the next deadline. If the loop is already a whole period or more
    /// late, the missed deadlines are counted and skipped (no catch-up burst): the
    /// wake-up is reported against the latest deadline already passed.
    #[inline]
    pub fn wait(&mut self) -> Wake {
        let now = now_ns();
        let mut skipped = 0;
        if now >= self.next_ns + self.period_ns {
            skipped = (now - self.next_ns) / self.period_ns;
            self.next_ns += skipped * self.period_ns;
            self.overruns += skipped;
        }
        let scheduled = self.next_ns;
        let actual = self.strategy.wait_until(scheduled);
        self.next_ns += self.period_ns;
        Wake {
            scheduled_ns: scheduled,
            actual_ns: actual,
            skipped,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wakes_on_or_after_each_deadline() {
        for kind in [WaitKind::Sleep, WaitKind::Spin, WaitKind::Hybrid] {
            let start = now_ns() + 1_000_000;
            let mut t = PeriodicTimer::new(start, 500_000, WaitStrategy { kind, spin_us: 50 });
            // Periods skipped so far: a test thread preempted for longer than a
            // period (a loaded CI host) skips them, and every later deadline is
            // that much further on.
            let mut skipped = 0;
            for k in 0..5 {
                let w = t.wait();
                skipped += w.skipped;
                assert_eq!(w.scheduled_ns, start + (k + skipped) * 500_000);
                assert!(w.actual_ns >= w.scheduled_ns);
            }
        }
    }

    #[test]
    fn overruns_are_counted_and_skipped() {
        let start = now_ns();
        let period = 1_000_000;
        let mut t = PeriodicTimer::new(start, period, WaitStrategy::default());
        t.wait();
        // Block for 5.5 periods: the next wait must skip instead of bursting.
        sleep_until_ns(start + 6_500_000);
        let w = t.wait();
        assert!(w.skipped >= 5, "{w:?}");
        assert_eq!(t.overruns(), w.skipped);
        // The skipped deadlines are not replayed: the next one is in the future of
        // the one just reported.
        assert_eq!(t.next_deadline(), w.scheduled_ns + period);
    }
}
