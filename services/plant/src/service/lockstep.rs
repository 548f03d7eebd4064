//! The plant's lockstep loop: publish frame k, wait for the answer to it for as
//! long as the bound controller lives, integrate to k+1.
//!
//! Nothing here turns elapsed time into a change of the trajectory. The wait
//! spins, then sleeps on the doorbell until the controller rings
//! ([`maglev_runtime::doorbell`]); while asleep the plant checks every 10 ms
//! whether the controller is still there (its process and its command
//! publisher), says every 5 s that it is still waiting (a `controller_waiting`
//! event and a warning), and ends the run, untouched, at
//! `[run] lockstep_wall_limit_ms` if one is set. Only a lost controller changes
//! what the plant does: it then runs on in its safe state, and the report calls
//! the run non-deterministic.

use anyhow::Result;
use maglev_runtime::doorbell::Side;
use maglev_runtime::{ipc, now_ns};
use maglev_types::{Stamped as _, event_kind};

use super::CONTROLLER_CHECK_NS;
use super::tick::Loop;
use crate::model::Command;
use crate::{Answer, PlantModel};

/// How often one wait says that it is still waiting, ns.
pub(crate) const WAITING_EVENT_NS: u64 = 5_000_000_000;
/// How often a wait reaps the nodes of crashed processes (so that a crashed
/// controller's publisher is seen to be gone), ns.
const REAP_NS: u64 = 1_000_000_000;

/// How one wait for an answer ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Waited {
    /// A valid or invalid answer to the frame.
    Answer(Answer),
    /// SIGINT/SIGTERM.
    Stopped,
    /// `[run] lockstep_wall_limit_ms` reached.
    WallLimit,
    /// The bound controller is gone.
    Lost,
}

impl<M: PlantModel> Loop<'_, M> {
    pub(super) fn lockstep(&mut self) -> Result<()> {
        let limit_ms = self.run.lockstep_wall_limit_ms;
        let started = now_ns();
        let wall_end = match limit_ms {
            0 => u64::MAX,
            ms => started.saturating_add(ms.saturating_mul(1_000_000)),
        };
        let mut newest: Option<Command<M>> = None;
        // Frame k+1 goes out as soon as the state reached k+1, before the truth and
        // digest of k+1 are done: the controller computes while the plant finishes.
        let mut early: Option<(u64, u64)> = None;
        for k in 0..self.run.ticks {
            if self.term.requested() {
                break;
            }
            if now_ns() >= wall_end {
                self.end_by_wall_limit(k, started);
                break;
            }
            let (frame_pub_ns, exec_pub) = match early.take() {
                Some(f) => f,
                None => self.publish_and_ring(),
            };
            // Once the controller is lost the plant stops waiting and runs on in its
            // safe state.
            let waited = if self.controller_lost_at.is_some() {
                // Whatever came meanwhile is taken (and a stranger's counted); a
                // successor bound since answers from the next tick on.
                match self.drain(k, frame_pub_ns, &mut newest)? {
                    Answer::None => Waited::Lost,
                    a => Waited::Answer(a),
                }
            } else {
                self.await_answer(k, frame_pub_ns, &mut newest, wall_end)?
            };
            // Every bound shadow and the fallback answer frame k too, before the
            // plant decides: they are bit-exact, and the fallback's answer is there.
            if !self.peers.is_empty()
                && matches!(waited, Waited::Answer(_) | Waited::Lost)
                && !self.await_peers(k, wall_end)?
            {
                if !self.term.requested() {
                    self.end_by_wall_limit(k, started);
                }
                break;
            }
            let waited = match (waited, self.switch_due()) {
                (Waited::Answer(a), Some(i)) => {
                    Waited::Answer(self.switch_to(i, (k, k), a, &mut newest))
                }
                (Waited::Lost, Some(i)) => {
                    Waited::Answer(self.switch_to(i, (k, k), Answer::None, &mut newest))
                }
                (w, _) => w,
            };
            let t1 = now_ns();
            match waited {
                // Stopped while waiting: tick k is not done (neither a miss nor a
                // safe-state tick), so the digest covers exactly the ticks done.
                Waited::Stopped => break,
                Waited::WallLimit => {
                    self.end_by_wall_limit(k, started);
                    break;
                }
                Waited::Lost => self.without_controller(k, &mut newest),
                Waited::Answer(a) => {
                    if let Some(applied) = self.decide(k, a, newest) {
                        newest = Some(applied);
                    }
                }
            }
            self.prepare_switch(k, k + 1);
            self.plant.advance();
            if k + 1 < self.run.ticks && !self.term.requested() {
                early = Some(self.publish_and_ring());
            }
            self.after_advance();
            let done = now_ns();
            self.exec.record(exec_pub + (done - t1));
            self.housekeeping(done);
        }
        Ok(())
    }

    /// Publishes the frame of the current tick and rings the controller: its
    /// publish stamp and how long that took, ns.
    #[inline]
    fn publish_and_ring(&mut self) -> (u64, u64) {
        let t0 = now_ns();
        let frame_pub_ns = self.publish_frame().publish_time_ns();
        self.waiter.ring(Side::Controller);
        (frame_pub_ns, now_ns() - t0)
    }

    /// A tick without the active controller: the fallback's answer, if it has
    /// one (kept in `newest`), else the safe state at once (nothing to hold).
    fn without_controller(&mut self, k: u64, newest: &mut Option<Command<M>>) {
        self.misses += 1;
        self.miss_causes.unanswered();
        if let Some(cmd) = self.fallback_for(Answer::None) {
            self.apply_fallback(k, Answer::None, &cmd);
            *newest = Some(cmd);
            return;
        }
        self.hold.stale_in_a_row = self.hold.safe_after.saturating_add(1);
        self.set_safe_state(true, k);
        self.close_peers(None, None);
    }

    /// Waits for the answer to frame `k`: spins, then sleeps until rung, for as
    /// long as the controller lives.
    fn await_answer(
        &mut self,
        k: u64,
        frame_pub_ns: u64,
        newest: &mut Option<Command<M>>,
        wall_end: u64,
    ) -> Result<Waited> {
        let since = now_ns();
        self.poll_start_ns = since;
        let mut next_check = since + CONTROLLER_CHECK_NS;
        let mut next_reap = since + REAP_NS;
        let mut next_say = since + WAITING_EVENT_NS;
        let mut answer = Answer::None;
        loop {
            answer = self.drain(k, frame_pub_ns, newest)?.max_with(answer);
            if answer != Answer::None {
                break;
            }
            if self.term.requested() {
                return Ok(Waited::Stopped);
            }
            if self.waiter.spin(since) {
                continue;
            }
            self.waiter.arm();
            answer = self.drain(k, frame_pub_ns, newest)?.max_with(answer);
            if answer != Answer::None {
                self.waiter.disarm();
                break;
            }
            self.waiter.sleep();
            let now = now_ns();
            if now >= wall_end {
                return Ok(Waited::WallLimit);
            }
            if now >= next_check {
                next_check = now + CONTROLLER_CHECK_NS;
                if now >= next_reap {
                    next_reap = now + REAP_NS;
                    ipc::cleanup_dead_nodes();
                }
                self.check_controller();
                if self.controller_lost_at.is_some() {
                    tracing::warn!(
                        "plant: tick {k}: the controller is gone; continuing in the safe state"
                    );
                    return Ok(Waited::Lost);
                }
            }
            if now >= next_say {
                next_say += WAITING_EVENT_NS;
                self.say_waiting(k, now - since);
            }
        }
        self.longest_wait_ns = self.longest_wait_ns.max(now_ns() - since);
        Ok(Waited::Answer(answer))
    }

    /// Still waiting for the answer to frame `k` after `waited_ns`: an event and a
    /// warning (off the hot path: only after 5 s of one wait).
    fn say_waiting(&mut self, k: u64, waited_ns: u64) {
        let s = waited_ns as f64 * 1e-9;
        let pid = self.bound_pid;
        tracing::warn!("plant: tick {k}: waiting for the controller, pid {pid}, alive, {s:.0} s");
        let sim = self.sim_ns();
        self.tel.event(
            event_kind::CONTROLLER_WAITING,
            k,
            sim,
            s,
            [u64::from(pid), 0, 0, 0],
        );
    }

    /// `[run] lockstep_wall_limit_ms` reached before tick `k`: the run ends there.
    fn end_by_wall_limit(&mut self, k: u64, started: u64) {
        self.wall_limit_reached = true;
        let s = (now_ns() - started) as f64 * 1e-9;
        tracing::warn!(
            "plant: the wall-clock limit (run.lockstep_wall_limit_ms = {}) ended the run at tick {k} after {s:.1} s",
            self.run.lockstep_wall_limit_ms
        );
        let sim = self.sim_ns();
        self.tel.event(event_kind::WALL_LIMIT, k, sim, s, [0; 4]);
    }
}
