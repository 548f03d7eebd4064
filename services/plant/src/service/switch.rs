//! Switching the active controller at a tick boundary (`[[controllers]]`
//! `switch_at_tick`): a shadow or the fallback becomes the active one, and the
//! active one takes its role. What follows is measured: the jump of the applied
//! command at the switch and the largest excursions in the next 100 ms.
//!
//! The switch exchanges the two controllers' ports and identities between the
//! loop's active fields and the peer, so that everything downstream (the hold
//! rule, the misses, the rejections, the latency histograms) follows the new
//! active controller unchanged. No allocation: the names are swapped, the
//! records preallocated.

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
    /// NaN until a command is applied at the switch.
    pub(super) jump: f64,
    pub(super) max_after: [f64; MAX_EXCURSIONS],
}

impl<M: PlantModel> Loop<'_, M> {
    /// The peer to make the active controller at tick `k`, if a switch is
    /// planned then.
    #[inline]
    pub(super) fn switch_due(&mut self, k: u64) -> Option<usize> {
        if let Some(i) = self.requested.take() {
            return Some(i);
        }
        let &(t, slot) = self.planned.get(self.next_switch)?;
        if t != k {
            return None;
        }
        self.next_switch += 1;
        self.peers.iter().position(|p| p.slot == slot)
    }

    /// Makes peer `i` the active controller at tick `k`, the active one's
    /// answer to the frame `frame` that tick applies (realtime k−1, lockstep k)
    /// being `answer` (its command in `newest`); returns the new active one's
    /// answer to that frame (its command now in `newest`). A peer that is gone
    /// is not switched to (evented, and warned).
    pub(super) fn switch_to(
        &mut self,
        i: usize,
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
        if self.switches.len() < MAX_SWITCHES {
            self.switches.push(SwitchRecord {
                tick: k,
                from,
                to,
                jump: f64::NAN,
                max_after: [0.0; MAX_EXCURSIONS],
            });
            self.transient_until = k.saturating_add(self.transient_ticks);
        }
        self.tel.event(
            event_kind::CONTROLLER_SWITCHED,
            k,
            sim,
            0.0,
            [from as u64, to as u64, 0, 0],
        );
        match new_answer {
            Some(c) => {
                *newest = Some(c);
                Answer::Valid
            }
            None if new_invalid => Answer::Invalid,
            None => Answer::None,
        }
    }

    /// Each command applied: the first one after a switch gives the switch's
    /// jump.
    #[inline]
    pub(super) fn note_applied(&mut self, cmd: &Command<M>) {
        let now = cmd.actuators();
        if let Some(s) = self.switches.last_mut()
            && s.jump.is_nan()
            && self.plant.tick() == s.tick
        {
            let before = self.last_applied.unwrap_or([0.0; MAX_ACTUATORS]);
            s.jump = now
                .iter()
                .zip(before)
                .map(|(a, b)| (a - b) * (a - b))
                .sum::<f64>()
                .sqrt();
        }
        self.last_applied = Some(now);
    }

    /// Each tick integrated: the excursions within [`TRANSIENT_S`] of the last
    /// switch.
    #[inline]
    pub(super) fn note_transient(&mut self, tick: u64, now: &Maxima) {
        if tick > self.transient_until {
            return;
        }
        if let Some(s) = self.switches.last_mut() {
            for (m, v) in s.max_after.iter_mut().zip(now.values) {
                *m = m.max(v);
            }
        }
    }
}
