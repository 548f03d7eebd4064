//! Why each deadline miss happened: of the late answer's four delays — the
//! plant's wake-up before it published the frame (the host), the frame's way to
//! the controller (host or transport), the controller's computation (the
//! controller), the answer's way back (the transport) — the largest, from the
//! stamps the answer carries when it comes; `never_answered` when it never does
//! (`maglev_types::miss_cause`). The causes add up to the misses.

use maglev_types::miss_cause;

/// The frame whose answer missed its deadline, until that answer comes.
#[derive(Debug, Clone, Copy)]
struct Pending {
    tick: u64,
    frame_pub_ns: u64,
    woke_late_ns: u64,
}

/// The misses by cause, and the one still waiting for its answer.
#[derive(Debug, Default, Clone, Copy)]
pub(crate) struct MissCauses {
    counts: [u64; 5],
    pending: Option<Pending>,
}

impl MissCauses {
    /// The answer to frame `tick` (published at `frame_pub_ns`, `woke_late_ns`
    /// after its tick's deadline) missed its deadline.
    #[inline]
    pub(crate) fn missed(&mut self, tick: u64, frame_pub_ns: u64, woke_late_ns: u64) {
        if self.pending.is_some() {
            // The previous missed frame was never answered.
            self.counts[miss_cause::NEVER_ANSWERED as usize] += 1;
        }
        self.pending = Some(Pending {
            tick,
            frame_pub_ns,
            woke_late_ns,
        });
    }

    /// A miss that no answer can explain (no controller bound).
    #[inline]
    pub(crate) fn unanswered(&mut self) {
        self.counts[miss_cause::NEVER_ANSWERED as usize] += 1;
    }

    /// The bound controller's command answering frame `tick` came: stamped
    /// received at `receive_ns` and published at `publish_ns` by the controller,
    /// seen by the plant at `now`.
    #[inline]
    pub(crate) fn answered(&mut self, tick: u64, receive_ns: u64, publish_ns: u64, now: u64) {
        let Some(p) = self.pending.filter(|p| p.tick == tick) else {
            return;
        };
        self.pending = None;
        let delays = [
            p.woke_late_ns,
            receive_ns.saturating_sub(p.frame_pub_ns),
            publish_ns.saturating_sub(receive_ns),
            now.saturating_sub(publish_ns),
        ];
        let mut cause = 0;
        for (i, d) in delays.iter().enumerate() {
            if *d > delays[cause] {
                cause = i;
            }
        }
        self.counts[cause] += 1;
    }

    /// The counts so far, a miss still waiting for its answer counted as never
    /// answered (until it comes), so that they add up to the misses.
    #[inline]
    pub(crate) fn counts(&self) -> [u64; 5] {
        let mut c = self.counts;
        if self.pending.is_some() {
            c[miss_cause::NEVER_ANSWERED as usize] += 1;
        }
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_miss_goes_to_its_largest_delay_and_an_unanswered_one_to_never() {
        let mut m = MissCauses::default();
        // Frame 1 published at 1000, 5 µs late; the controller got it at 2000,
        // published at 250 000 (computed for 248 µs), the plant saw it at 251 000.
        m.missed(1, 1_000, 5_000);
        assert_eq!(m.counts()[miss_cause::NEVER_ANSWERED as usize], 1);
        m.answered(1, 2_000, 250_000, 251_000);
        // Frame 2's answer came late in transit; frame 3's never came.
        m.missed(2, 10_000, 0);
        m.answered(2, 11_000, 12_000, 400_000);
        m.missed(3, 20_000, 0);
        m.missed(4, 30_000, 300_000);
        m.answered(4, 31_000, 32_000, 33_000);
        // An answer to a frame that was not missed changes nothing.
        m.answered(9, 0, 0, 1);
        let c = m.counts();
        assert_eq!(c[miss_cause::CONTROLLER_LATE as usize], 1);
        assert_eq!(c[miss_cause::ANSWER_LATE as usize], 1);
        assert_eq!(c[miss_cause::NEVER_ANSWERED as usize], 1);
        assert_eq!(c[miss_cause::PLANT_WOKE_LATE as usize], 1);
        assert_eq!(c.iter().sum::<u64>(), 4);
    }
}
