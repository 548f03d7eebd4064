//! Switching the active controller at a tick boundary (`[[controllers]]`
//! `switch_at_tick`, `maglev ctl switch`): a shadow or the fallback becomes the
//! active one, and the active one takes its role. What follows is measured: the
//! jump of the applied command at the switch and the largest excursions in the
//! next 100 ms.
//!
//! A switch takes two ticks. At the tick before it, once the plant has decided
//! what it applies, it sends that command on the new controller's align stream
//! ([`maglev_types::align_service_name`]) before it publishes the next frame,
//! whose answer is the first the plant applies from it: the controller can
//! align its state with it (bumpless transfer: the PID sets its integrators)
//! before it answers that frame. At the switch's tick the loop exchanges the two
//! controllers' ports and identities between its active fields and the peer,
//! so that everything downstream (the hold rule, the misses, the rejections,
//! the latency histograms) follows the new active controller unchanged. No
//! allocation: the names are swapped, the records preallocated.

use maglev_runtime::ipc::{self, Pub};
use maglev_types::{Actuated as _, MAX_ACTUATORS, MAX_EXCURSIONS, Stamped as _, event_kind};

use super::tick::Loop;
use crate::model::Command;
use crate::{Answer, Maxima, PlantModel};

/// The switches recorded at most (those planned and asked for; the counts of
/// `controller_switched` events go on).
pub(super) const MAX_SWITCHES: usize = 64;

/// How long after a switch its transient is measured, s.
pub(crate) const TRANSIENT_S: f64 = 0.1;

/// A switch, as the loop records it.
#[derive(Debug, Clone, Copy)]
pub(super) struct SwitchRecord {
    pub(super) tick: u64,
    pub(super) from: usize,
    pub(super) to: usize,
    /// Whether the new active controller was sent a command to align with.
    pub(super) align_sent: bool,
    /// NaN until a command is applied at the switch.
    pub(super) jump: f64,
    /// The tick the jump was measured at (its first fresh answer applied).
    pub(super) jump_tick: u64,
    pub(super) max_after: [f64; MAX_EXCURSIONS],
}

/// The loop's switching state.
pub(super) struct Switching<M: PlantModel> {
    /// The planned switches: (tick, index in `[[controllers]]`), in tick order.
    planned: Vec<(u64, usize)>,
    /// The next of them.
    next: usize,
    /// A switch asked for from outside (`maglev ctl`): the peer.
    pub(super) requested: Option<usize>,
    /// The switch of the next tick, prepared (its align sample sent): the peer
    /// and whether a command was sent to align with.
    pending: Option<(usize, bool)>,
    /// The switches made (capacity [`MAX_SWITCHES`]).
    pub(super) records: Vec<SwitchRecord>,
    /// The last tick of the last switch's transient window.
    transient_until: u64,
    /// Ticks in a transient window (100 ms).
    transient_ticks: u64,
    /// The last command applied.
    last_applied: Option<Command<M>>,
    /// The plant's publisher on each controller's align stream, by its index
    /// in `[[controllers]]`.
    align_pubs: Vec<Pub<Command<M>>>,
}

impl<M: PlantModel> Switching<M> {
    /// The switching state of a run with the switches `planned`, a control
    /// period of `period_ns`, and the align publishers `align_pubs`.
    pub(super) fn new(
        planned: Vec<(u64, usize)>,
        period_ns: u64,
        align_pubs: Vec<Pub<Command<M>>>,
    ) -> Self {
        Switching {
            planned,
            next: 0,
            requested: None,
            pending: None,
            records: Vec::with_capacity(MAX_SWITCHES),
            transient_until: 0,
            transient_ticks: (TRANSIENT_S * 1e9 / period_ns.max(1) as f64).ceil() as u64,
            last_applied: None,
            align_pubs,
        }
    }

    /// Whether a switch is asked for or prepared (a second one must wait).
    pub(super) fn busy(&self) -> bool {
        self.requested.is_some() || self.pending.is_some()
    }
}

impl<M: PlantModel> Loop<'_, M> {
    /// The peer to make the active controller at this tick, and whether it was
    /// sent a command to align with: the switch prepared at the tick before.
    #[inline]
    pub(super) fn switch_due(&mut self) -> Option<(usize, bool)> {
        self.sw.pending.take()
    }

    /// Once tick `k`'s command is decided, before the frame `frame` goes out
    /// (realtime k, lockstep k + 1: the one whose answer tick k + 1 applies): if
    /// a switch is due at `k + 1` (asked for, or planned at that tick or missed
    /// for another one), prepares it: sends the peer the last applied command
    /// to align with, stamped with `frame`.
    #[inline]
    pub(super) fn prepare_switch(&mut self, k: u64, frame: u64) {
        if self.sw.pending.is_some() {
            return;
        }
        let i = match self.sw.requested.take() {
            Some(i) => i,
            None => {
                let Some(&(t, slot)) = self.sw.planned.get(self.sw.next) else {
                    return;
                };
                if t > k + 1 {
                    return;
                }
                self.sw.next += 1;
                match self.peers.iter().position(|p| p.slot == slot) {
                    Some(i) => i,
                    // The active one already (switched to it by hand meanwhile).
                    None => return,
                }
            }
        };
        let sent = self.send_align(i, frame);
        self.sw.pending = Some((i, sent));
    }

    /// Sends peer `i` the last command applied on its align stream, stamped
    /// with the frame `frame`; whether there was one to send and iceoryx2 took
    /// it.
    fn send_align(&mut self, i: usize, frame: u64) -> bool {
        let (Some(p), Some(mut cmd)) = (self.peers.get(i), self.sw.last_applied) else {
            return false;
        };
        let Some(publisher) = self.sw.align_pubs.get(p.slot) else {
            return false;
        };
        cmd.set_tick(frame);
        let sent = ipc::try_send(publisher, cmd);
        if !sent {
            self.send_failures += 1;
        }
        sent
    }

    /// Makes peer `i` (sent a command to align with: `align_sent`) the active
    /// controller at tick `k`, the active one's
    /// answer to the frame `frame` that tick applies (realtime k−1, lockstep k)
    /// being `answer` (its command in `newest`); returns the new active one's
    /// answer to that frame (its command now in `newest`). A peer that is gone
    /// is not switched to (evented, and warned).
    pub(super) fn switch_to(
        &mut self,
        (i, align_sent): (usize, bool),
        (k, frame): (u64, u64),
        answer: Answer,
        newest: &mut Option<Command<M>>,
    ) -> Answer {
        let sim = self.sim_ns();
        let Some(p) = self.peers.get_mut(i) else {
            return answer;
        };
        if !p.bound() {
            tracing::warn!(
                "plant: tick {k}: no switch to the controller `{}`: it is gone",
                p.name
            );
            self.tel.event(
                event_kind::SWITCH_REFUSED,
                k,
                sim,
                f64::from(p.pid),
                [p.slot as u64, 0, 0, 0],
            );
            return answer;
        }
        let old_answer = (answer == Answer::Valid)
            .then_some(*newest)
            .flatten()
            .filter(|c| c.tick() == frame);
        let new_answer = p.answer.take();
        let new_invalid = std::mem::replace(&mut p.invalid_now, answer == Answer::Invalid);
        p.answer = old_answer;
        std::mem::swap(&mut self.command_sub, &mut p.sub);
        std::mem::swap(&mut self.bound_id, &mut p.id);
        std::mem::swap(&mut self.bound_pid, &mut p.pid);
        std::mem::swap(&mut self.bound_hello, &mut p.hello);
        std::mem::swap(&mut self.active_slot, &mut p.slot);
        std::mem::swap(&mut self.active_name, &mut p.name);
        std::mem::swap(&mut self.active_stats, &mut p.stats);
        std::mem::swap(&mut self.controller_lost_at, &mut p.lost_at);
        let (from, to) = (p.slot, self.active_slot);
        tracing::info!(
            "plant: tick {k}: the controller `{}` is the active one, `{}` is now a {}",
            self.active_name,
            p.name,
            p.role.as_str()
        );
        self.record_switch(k, from, to, align_sent);
        match new_answer {
            Some(c) => {
                *newest = Some(c);
                Answer::Valid
            }
            None if new_invalid => Answer::Invalid,
            None => Answer::None,
        }
    }

    /// Records and events the switch at `k` from the controller of index `from`
    /// in `[[controllers]]` to the one of index `to`.
    fn record_switch(&mut self, k: u64, from: usize, to: usize, align_sent: bool) {
        let sw = &mut self.sw;
        if sw.records.len() < MAX_SWITCHES {
            sw.records.push(SwitchRecord {
                tick: k,
                from,
                to,
                align_sent,
                jump: f64::NAN,
                jump_tick: 0,
                max_after: [0.0; MAX_EXCURSIONS],
            });
            sw.transient_until = k.saturating_add(sw.transient_ticks);
        }
        let sim = self.sim_ns();
        self.tel.event(
            event_kind::CONTROLLER_SWITCHED,
            k,
            sim,
            0.0,
            [from as u64, to as u64, u64::from(align_sent), 0],
        );
    }

    /// Each command applied (`fresh`: the active controller's answer to this
    /// tick's frame): the first fresh one from a switch on gives the switch's
    /// jump (the norm of the change of every actuator channel from the command
    /// applied before it; a command held meanwhile is not the new controller's).
    #[inline]
    pub(super) fn note_applied(&mut self, cmd: &Command<M>, fresh: bool) {
        let tick = self.plant.tick();
        let sw = &mut self.sw;
        if let Some(s) = sw.records.last_mut()
            && s.jump.is_nan()
            && fresh
            && tick >= s.tick
        {
            let before = sw
                .last_applied
                .map_or([0.0; MAX_ACTUATORS], |c| c.actuators());
            s.jump_tick = tick;
            s.jump = cmd
                .actuators()
                .iter()
                .zip(before)
                .map(|(a, b)| (a - b) * (a - b))
                .sum::<f64>()
                .sqrt();
        }
        sw.last_applied = Some(*cmd);
    }

    /// Each tick integrated: the excursions within [`TRANSIENT_S`] of the last
    /// switch.
    #[inline]
    pub(super) fn note_transient(&mut self, tick: u64, now: &Maxima) {
        if tick > self.sw.transient_until {
            return;
        }
        if let Some(s) = self.sw.records.last_mut() {
            for (m, v) in s.max_after.iter_mut().zip(now.values) {
                *m = m.max(v);
            }
        }
    }
}
