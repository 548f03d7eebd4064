//! The controllers bound beside the active one (`[[controllers]]` with the role
//! `shadow` or `fallback`): each on its own command stream, each tick's answer
//! checked like the active's, compared channel by channel with the command the
//! plant applied, and never applied, except the fallback's when the active one
//! has no valid answer (`Loop::decide`).
//!
//! Nothing here allocates once the loop runs: the difference histograms are
//! made at the start, with fixed bounds.

use anyhow::{Context, Result};
use hdrhistogram::Histogram;
use maglev_runtime::controllers::{ControllerEntry, Role};
use maglev_runtime::ipc::{self, Factory, Sub};
use maglev_runtime::rt;
use maglev_runtime::stats::{ChannelDifference, PeerFigures};
use maglev_types::{Actuated, Handshake, MAX_ACTUATORS, Stamped as _, runner};

use super::connect::Bound;
use crate::model::Command;
use crate::{CommandCheck, PlantModel};

/// Differences are recorded in billionths of the channel's unit (nA, nN)...
const SCALE: f64 = 1e9;
/// ... up to 10⁶ units (saturating beyond).
const MAX_SCALED: u64 = 1_000_000_000_000_000;

/// A shadow or the fallback, bound.
pub(super) struct Peer<M: PlantModel> {
    /// Its index in `[[controllers]]` (and in the plant's command streams).
    pub(super) slot: usize,
    pub(super) name: String,
    pub(super) role: Role,
    pub(super) sub: Sub<Command<M>>,
    pub(super) id: u128,
    pub(super) pid: u32,
    pub(super) hello: Handshake,
    /// Tick at which it was lost; it is then unbound.
    pub(super) lost_at: Option<u64>,
    /// Its valid (possibly scaled) answer to the tick being answered.
    pub(super) answer: Option<Command<M>>,
    /// Its answer to the tick being answered was non-finite.
    pub(super) invalid_now: bool,
    /// What it did while it was not the active controller.
    pub(super) stats: PeerStats,
}

/// What a controller did while it was a shadow or the fallback: its counts and
/// the distributions of its difference from the applied command.
pub(super) struct PeerStats {
    counts: Counts,
    diff: Diff,
    /// The machine's actuator channels: names and units.
    names: &'static [(&'static str, &'static str)],
}

impl PeerStats {
    /// Empty, for a machine whose command has the actuator channels `names`.
    pub(super) fn new(names: &'static [(&'static str, &'static str)]) -> Result<Self> {
        Ok(PeerStats {
            counts: Counts::default(),
            diff: Diff::new(names.len()).context("the difference histograms")?,
            names,
        })
    }

    /// Whether it holds anything (the controller was ever a peer).
    pub(super) fn is_empty(&self) -> bool {
        self.counts.answered + self.counts.missed + self.counts.invalid == 0
    }
}

/// What a peer did over the run.
#[derive(Debug, Clone, Copy, Default)]
struct Counts {
    answered: u64,
    missed: u64,
    late: u64,
    invalid: u64,
    over_limit: u64,
    applied: u64,
    compared: u64,
    identical: u64,
}

impl<M: PlantModel> Peer<M> {
    /// The peer `entry`, number `slot` of `[[controllers]]`, bound as `b`.
    pub(super) fn new(
        slot: usize,
        entry: &ControllerEntry,
        sub: Sub<Command<M>>,
        b: &Bound,
    ) -> Result<Self> {
        Ok(Peer {
            slot,
            name: entry.name.clone(),
            role: entry.role,
            sub,
            id: b.id,
            pid: b.hello.pid,
            hello: b.hello,
            lost_at: None,
            answer: None,
            invalid_now: false,
            stats: PeerStats::new(<Command<M> as Actuated>::ACTUATORS)?,
        })
    }

    /// Whether it is bound and its answers are taken.
    #[inline]
    pub(super) fn bound(&self) -> bool {
        self.lost_at.is_none()
    }

    /// Ticks its answer was applied so far.
    pub(super) fn applied_ticks(&self) -> u64 {
        self.stats.counts.applied
    }

    /// Whether it has answered the tick being answered (validly or not).
    #[inline]
    pub(super) fn has_answered(&self) -> bool {
        self.answer.is_some() || self.invalid_now
    }

    /// Takes its queued commands: keeps its answer to `tick` (checked and, beyond
    /// the limit, scaled as the plant would), counts the rest.
    #[inline]
    pub(super) fn drain(&mut self, plant: &M, tick: u64) -> Result<()> {
        while let Some((cmd, origin)) = ipc::receive_with_origin(&self.sub)? {
            let t = cmd.tick();
            if origin != self.id || t > tick {
                continue;
            }
            if t < tick {
                self.stats.counts.late += 1;
                continue;
            }
            match plant.check(&cmd) {
                CommandCheck::Valid => self.answer = Some(cmd),
                CommandCheck::NonFinite => {
                    self.stats.counts.invalid += 1;
                    self.invalid_now = true;
                }
                CommandCheck::Clamped(c, _) => {
                    self.stats.counts.over_limit += 1;
                    self.answer = Some(c);
                }
            }
        }
        Ok(())
    }

    /// Ends the tick being answered: counts the answer, compares it with
    /// `applied` (the fresh command another controller gave and the plant
    /// applied), notes whether its own was applied, and forgets it.
    #[inline]
    pub(super) fn close(&mut self, applied: Option<&Command<M>>, own_applied: bool) {
        if !self.bound() {
            return;
        }
        match &self.answer {
            Some(mine) => {
                self.stats.counts.answered += 1;
                if own_applied {
                    self.stats.counts.applied += 1;
                } else if let Some(a) = applied {
                    self.stats.counts.compared += 1;
                    if self.stats.diff.record(&mine.actuators(), &a.actuators()) {
                        self.stats.counts.identical += 1;
                    }
                }
            }
            None if !self.invalid_now => self.stats.counts.missed += 1,
            None => {}
        }
        self.answer = None;
        self.invalid_now = false;
    }

    /// Whether its command publisher and its process are still there (a walk of
    /// the stream's publisher table and `kill(pid, 0)`).
    pub(super) fn alive(&self, stream: &Factory<Command<M>>) -> bool {
        ipc::has_publisher(stream, self.id) && rt::process_alive(self.pid)
    }

    /// Its figures for `plant.json`.
    pub(super) fn figures(&self) -> PeerFigures {
        self.stats
            .figures(&self.name, self.role.as_str(), &self.hello, self.lost_at)
    }
}

impl PeerStats {
    /// The figures of the controller `name` (announced as `hello`) as `role`.
    pub(super) fn figures(
        &self,
        name: &str,
        role: &str,
        hello: &Handshake,
        lost_at: Option<u64>,
    ) -> PeerFigures {
        let c = &self.counts;
        PeerFigures {
            name: name.to_string(),
            role: role.to_string(),
            pid: hello.pid,
            runner: runner::name(hello.runner).into(),
            answered: c.answered,
            missed: c.missed,
            late: c.late,
            invalid: c.invalid,
            over_limit: c.over_limit,
            applied_ticks: c.applied,
            compared_ticks: c.compared,
            identical_ticks: c.identical,
            difference: self.diff.figures(self.names, c.compared),
            lost_at_tick: lost_at,
        }
    }
}

/// The distributions of the absolute difference per channel, and of the norm.
struct Diff {
    channels: usize,
    /// One per channel, then the norm's.
    hists: Vec<Histogram<u64>>,
    /// The exact largest of each, same order.
    max: [f64; MAX_ACTUATORS + 1],
}

impl Diff {
    fn new(channels: usize) -> Result<Self, hdrhistogram::CreationError> {
        let hists = (0..=channels)
            .map(|_| Histogram::new_with_bounds(1, MAX_SCALED, 3))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Diff {
            channels,
            hists,
            max: [0.0; MAX_ACTUATORS + 1],
        })
    }

    /// Records `a − b`; returns whether every channel was bit-identical.
    #[inline]
    fn record(&mut self, a: &[f64; MAX_ACTUATORS], b: &[f64; MAX_ACTUATORS]) -> bool {
        let mut identical = true;
        let mut sq = 0.0;
        for i in 0..self.channels {
            identical &= a[i].to_bits() == b[i].to_bits();
            let d = (a[i] - b[i]).abs();
            sq += d * d;
            self.put(i, d);
        }
        self.put(self.channels, sq.sqrt());
        identical
    }

    #[inline]
    fn put(&mut self, i: usize, d: f64) {
        self.max[i] = self.max[i].max(d);
        // Scaled to an integer, rounded; 0 stays 0 (an HdrHistogram counts 0 too).
        let v = (d * SCALE).round().min(MAX_SCALED as f64) as u64;
        self.hists[i].saturating_record(v);
    }

    /// Per channel `names[i]` and the norm, once `compared` ticks were compared
    /// (none: an empty list).
    fn figures(&self, names: &[(&str, &str)], compared: u64) -> Vec<ChannelDifference> {
        if compared == 0 {
            return Vec::new();
        }
        let unit = names.first().map_or("", |n| n.1);
        names
            .iter()
            .copied()
            .chain(std::iter::once(("norm", unit)))
            .enumerate()
            .map(|(i, (channel, unit))| {
                let h = &self.hists[i];
                ChannelDifference {
                    channel: channel.into(),
                    unit: unit.into(),
                    p50: h.value_at_quantile(0.5) as f64 / SCALE,
                    p99: h.value_at_quantile(0.99) as f64 / SCALE,
                    max: self.max[i],
                }
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn identical_commands_differ_by_zero_and_others_by_their_distance() {
        let mut d = Diff::new(2).unwrap();
        let a = [1.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        assert!(d.record(&a, &a));
        let mut b = a;
        b[0] = 4.0;
        b[1] = 6.0;
        assert!(!d.record(&a, &b));
        let f = d.figures(&[("Fx", "N"), ("Fy", "N")], 2);
        assert_eq!(f.len(), 3);
        assert_eq!(f[0].max, 3.0);
        assert_eq!(f[1].max, 4.0);
        assert_eq!(f[2].channel, "norm");
        assert_eq!(f[2].max, 5.0);
        assert_eq!(f[2].p50, 0.0, "half the ticks were identical");
        assert!((f[2].p99 - 5.0).abs() < 5.0 * 1e-3, "{:?}", f[2]);
        assert!(d.figures(&[("Fx", "N")], 0).is_empty());
    }
}
