//! The loop's part for the controllers beside the active one
//! ([`super::peers`]): their answers drained with the active's, compared each
//! tick with what was applied, the fallback's applied in the same tick when the
//! active one has no valid answer, and a peer that is gone unbound.

use anyhow::Result;
use maglev_runtime::controllers::FallbackPolicy;
use maglev_runtime::{ipc, now_ns};
use maglev_types::event_kind;

use super::tick::Loop;
use crate::model::Command;
use crate::{Answer, PlantModel};

/// `FALLBACK_ENGAGED`'s why: the active controller did not answer in time...
const WHY_MISSED: u64 = 0;
/// ... its answer was non-finite ...
const WHY_INVALID: u64 = 1;
/// ... it is gone.
const WHY_GONE: u64 = 2;

impl<M: PlantModel> Loop<'_, M> {
    /// Takes every bound peer's queued commands, keeping each one's answer to
    /// `tick`.
    #[inline]
    pub(super) fn drain_peers(&mut self, tick: u64) -> Result<()> {
        let plant = &self.plant;
        for p in self.peers.iter_mut().filter(|p| p.bound()) {
            p.drain(plant, tick)?;
        }
        Ok(())
    }

    /// The fallback's answer, when it is to be applied instead of the active
    /// controller's `answer`: the active one has no valid answer (or
    /// `fallback_policy = "switch"` switched for good) and the fallback has one.
    #[inline]
    pub(super) fn fallback_for(&self, answer: Answer) -> Option<Command<M>> {
        if answer == Answer::Valid && !self.switched {
            return None;
        }
        self.fallback
            .and_then(|i| self.peers.get(i))
            .and_then(|p| p.answer)
    }

    /// Applies the fallback's answer `cmd` for tick `k`, in place of the active
    /// controller's `answer`; the first tick of a stretch is evented.
    #[inline]
    pub(super) fn apply_fallback(&mut self, k: u64, answer: Answer, cmd: &Command<M>) {
        let _ = self.hold.decide(Answer::Valid, true);
        self.apply(cmd, k, false);
        if self.on_fallback.is_none() {
            let why = if self.controller_lost_at.is_some() {
                WHY_GONE
            } else if answer == Answer::Invalid {
                WHY_INVALID
            } else {
                WHY_MISSED
            };
            let (slot, so_far) = self
                .fallback
                .and_then(|i| self.peers.get(i))
                .map_or((0, 0), |p| (p.slot as u64, p.applied_ticks()));
            let sim = self.sim_ns();
            let frame = k.saturating_sub(1);
            self.tel.event(
                event_kind::FALLBACK_ENGAGED,
                frame,
                sim,
                0.0,
                [slot, why, so_far, 0],
            );
        }
        self.on_fallback = Some(self.on_fallback.map_or(1, |n| n + 1));
        if self.fallback_policy == FallbackPolicy::Switch {
            self.switched = true;
        }
        self.close_peers(Some(cmd), self.fallback);
    }

    /// The active controller's answer is applied again at tick `k`: the end of a
    /// stretch on the fallback, evented.
    #[inline]
    pub(super) fn release_fallback(&mut self, k: u64) {
        if let Some(n) = self.on_fallback.take() {
            let sim = self.sim_ns();
            self.tel
                .event(event_kind::FALLBACK_RELEASED, k, sim, 0.0, [n, 0, 0, 0]);
        }
    }

    /// Ends the tick for every peer: each answer compared with `applied` (a
    /// fresh command of another controller that the plant applied), the peer
    /// `applied_peer` credited with its own.
    #[inline]
    pub(super) fn close_peers(
        &mut self,
        applied: Option<&Command<M>>,
        applied_peer: Option<usize>,
    ) {
        for (i, p) in self.peers.iter_mut().enumerate() {
            p.close(applied, applied_peer == Some(i));
        }
    }

    /// Unbinds every peer whose command publisher or process is gone (about once
    /// a second in realtime, every 10 ms of a lockstep wait): event `peer_lost`;
    /// the run goes on.
    pub(super) fn check_peers(&mut self) {
        let tick = self.plant.tick();
        let sim = self.sim_ns();
        let mut any = false;
        for p in self.peers.iter_mut().filter(|p| p.bound()) {
            if p.alive(&self.streams.commands[p.slot]) {
                continue;
            }
            p.lost_at = Some(tick);
            any = true;
            tracing::warn!(
                "plant: tick {tick}: the {} controller `{}` (pid {}) is gone; the run goes on without it",
                p.role.as_str(),
                p.name,
                p.pid
            );
            self.tel.event(
                event_kind::PEER_LOST,
                tick,
                sim,
                f64::from(p.pid),
                [p.slot as u64, 0, 0, 0],
            );
        }
        if any {
            ipc::cleanup_dead_nodes();
        }
    }

    /// Lockstep: waits until every bound peer has answered frame `k` (or is
    /// gone, or the run stops: `false`). Spins, then sleeps on the doorbell,
    /// which every controller rings; checks the peers every 10 ms.
    pub(super) fn await_peers(&mut self, k: u64, wall_end: u64) -> Result<bool> {
        let since = now_ns();
        let mut next_check = since + super::CONTROLLER_CHECK_NS;
        let mut next_say = since + super::lockstep::WAITING_EVENT_NS;
        loop {
            self.drain_peers(k)?;
            if self.peers.iter().all(|p| !p.bound() || p.has_answered()) {
                return Ok(true);
            }
            if self.term.requested() || now_ns() >= wall_end {
                return Ok(false);
            }
            if self.waiter.spin(since) {
                continue;
            }
            self.waiter.arm();
            self.drain_peers(k)?;
            if self.peers.iter().all(|p| !p.bound() || p.has_answered()) {
                self.waiter.disarm();
                return Ok(true);
            }
            self.waiter.sleep();
            let now = now_ns();
            if now >= next_check {
                next_check = now + super::CONTROLLER_CHECK_NS;
                self.check_peers();
            }
            if now >= next_say {
                next_say += super::lockstep::WAITING_EVENT_NS;
                self.say_peer_waiting(k, now - since);
            }
        }
    }

    /// Still waiting for a peer's answer to frame `k` after `waited_ns`: an event
    /// and a warning naming it (off the hot path: after 5 s of one wait).
    fn say_peer_waiting(&mut self, k: u64, waited_ns: u64) {
        let s = waited_ns as f64 * 1e-9;
        let Some(p) = self.peers.iter().find(|p| p.bound() && !p.has_answered()) else {
            return;
        };
        let (name, pid) = (p.name.clone(), p.pid);
        tracing::warn!(
            "plant: tick {k}: waiting for the controller `{name}`, pid {pid}, alive, {s:.0} s"
        );
        let sim = self.sim_ns();
        self.tel.event(
            event_kind::CONTROLLER_WAITING,
            k,
            sim,
            s,
            [u64::from(pid), 0, 0, 0],
        );
    }
}
